# arl-corridor flown by ArduPilot 4.5.7 SITL with the paper's airframe (`--frame paper`: a quad
# frame whose power matches the paper's UAV) instead of the built-in mock: the same world
# and fleet as configs/fleet.yaml, every vehicle's MAVLink connection pointing at a SITL
# instance's first serial port (SERIAL0, TCP; instance i listens on 5760 + 10 i). Start the
# instances, then the bridge (it learns SITL's speedup from the vehicles' own clocks):
#
#   gcs-bridge sitl --fleet configs/fleet-ardupilot-sitl-paper.yaml --frame paper [--speedup 5]
#   gcs-bridge --fleet configs/fleet-ardupilot-sitl-paper.yaml
#
# `gcs-bridge sitl` runs one SITL per vehicle (ArduCopter for a UAV, ArduRover for the UGV)
# with home at its start (depot B), its system id, and BATT_CAPACITY set from battery_j at
# SITL's fixed 12.6 V pack (287.7 kJ: 6343 mAh), so BATTERY_STATUS counts down battery_j.
# What SITL does differently from the paper's model, and what this file says about it
# (measured with `python benchmarks/bench_sitl_phases.py`):
# - the copters fly 16 m/s at 1x the paper's power (max_speed_mps, power_factor);
# - a climb to the cruise layer (30 m, 40 m) takes up to 18 s, a landing from it up to 42 s
#   (ArduCopter's WPNAV_SPEED_UP 2.5 m/s, WPNAV_SPEED_DN 1.5 m/s, LAND_SPEED 0.5 m/s below
#   10 m): the rules' take-off and landing windows and energies;
# - the SITL rover draws 138 W at 4.4 m/s and 0.5 W standing (BATTERY_STATUS), 0.055x the
#   paper's UGV (2.5 kW moving, 200 W idle): its power_factor;
# - SITL's pack never charges: the bridge integrates the charge curve on a charging pad and
#   sets the autopilot's state of charge before take-off (charge_source: bridge);
# - a SITL rover cannot carry a copter (two simulations do not touch): ugv_carries_uavs false,
#   so copters land on a parked rover, charge there, and take off before it drives on.
# Units: metres, seconds, joules. Positions are local ENU (x east, y north) relative to `origin`.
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
     power_factor: 1, charge_source: bridge, connection: "tcp:127.0.0.1:5760", system_id: 1}
  - {id: uav2, type: uav, start: B, battery_j: 287700, max_speed_mps: 16,
     power_factor: 1, charge_source: bridge, connection: "tcp:127.0.0.1:5770", system_id: 2}
  - {id: ugv1, type: ugv, start: B, battery_j: 25010000, max_speed_mps: 4.5, pads: 2,
     power_factor: 0.055, connection: "tcp:127.0.0.1:5780", system_id: 3}

rules:
  off_pad_landing: true
  ugv_carries_uavs: false
  takeoff_time_s: 18
  takeoff_energy_j: 4300
  landing_time_s: 42
  landing_energy_j: 10000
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
