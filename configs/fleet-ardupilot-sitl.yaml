# arl-corridor flown by ArduPilot SITL instead of the built-in mock: the same
# world and fleet as configs/fleet.yaml, with every vehicle's MAVLink
# connection pointing at a SITL instance's first serial port (SERIAL0, TCP).
# Start the instances first (from an ardupilot checkout), e.g.
#
#   sim_vehicle.py -v ArduCopter -I0 --sysid 1 -l 39.6206916,-76.6882373,0,0 --no-mavproxy
#   sim_vehicle.py -v ArduCopter -I1 --sysid 2 -l 39.6206916,-76.6882373,0,0 --no-mavproxy
#   sim_vehicle.py -v Rover      -I2 --sysid 3 -l 39.6206916,-76.6882373,0,0 --no-mavproxy
#
# (instance i listens on tcp:5760 + 10 i; the location is depot B, where all three
# start), then run `gcs-bridge --fleet configs/fleet-ardupilot-sitl.yaml`.
# Set each UAV's BATT_CAPACITY to match battery_j (287.7 kJ at 22.2 V is 3600 mAh)
# so the bridge's energy readings agree with the plan's.
# Units: metres, seconds, joules. Positions are local ENU (x east, y north)
# relative to `origin`.
scenario: arl-corridor
origin: {lat: 39.5, lon: -76.7, alt: 0.0}
map: {x_min: 0, x_max: 20000, y_min: 0, y_max: 20000}

roads:
  - id: A
    points: [[6290, 11140], [5700, 11450], [4050, 13130], [4110, 13550], [5460, 15310],
             [5980, 17020], [7230, 18750], [6800, 19090]]
  - id: B
    points: [[6290, 11140], [6060, 10320], [5600, 10500], [3870, 10760], [2700, 10620],
             [1720, 11590], [1360, 12250], [1010, 13400]]
  - id: C
    points: [[6290, 11140], [8270, 10420], [9900, 9580], [10220, 9260], [10400, 8350],
             [13630, 5160], [14820, 4330], [17480, 2960], [18000, 2980], [17100, 2300],
             [16990, 1810], [17490, 1510]]

depots:
  - {id: A, x: 6800, y: 19090}
  - {id: B, x: 1010, y: 13400}
  - {id: C, x: 17490, y: 1510}

vehicles:
  - {id: uav1, type: uav, start: B, battery_j: 287700, max_speed_mps: 16,
     connection: "tcp:127.0.0.1:5760", system_id: 1}
  - {id: uav2, type: uav, start: B, battery_j: 287700, max_speed_mps: 16,
     connection: "tcp:127.0.0.1:5770", system_id: 2}
  - {id: ugv1, type: ugv, start: B, battery_j: 25010000, max_speed_mps: 4.5, pads: 2,
     connection: "tcp:127.0.0.1:5780", system_id: 3}

rules:
  off_pad_landing: true
  dock_radius_m: 30
  visit_radius_m: 50
  road_tolerance_m: 10

planner:
  time_step_s: 300
  road_spacing_m: 1200
  grid_spacing_m: 1500
  uav_energy_levels: 100
  ugv_energy_levels: 1000
  compute_budget_s: 60
  step_s: 300
  reserve_fraction: 0.05    # real flights keep a reserve (the bridge adds its own margin)
  solvers: [greedy, sortie]

mock:
  enabled: false            # the vehicles are SITL instances: the bridge starts nothing

mqtt:
  url: null
