# arl-strict: arl-corridor with the ARL document's stricter rules:
# only depot B charges UAVs (3 pads); landing 0.5 min / 7.2 kJ, take-off 0.1 min / 4 kJ;
# the UGV spends 1.1 J per J delivered, moves <= 1 m/s while a UAV lands or takes off
# and <= 3 m/s while charging; one UAV lands or takes off at a time; no off-pad landings.
# flown by the built-in mock fleet (sitl-mock), which gcs-bridge starts itself.
# Units: metres, seconds, joules. Positions are local ENU (x east, y north)
# relative to `origin`.
scenario: arl-strict
origin: {lat: 39.5, lon: -76.7, alt: 0.0}
map: {x_min: 0, x_max: 20000, y_min: 0, y_max: 20000}

# The road network G_R: a "Y" of three arms from the junction (6290, 11140).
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

# Only depot B (the base) charges UAVs, on 3 pads.
depots:
  - {id: A, x: 6800, y: 19090, charges_uavs: false}
  - {id: B, x: 1010, y: 13400, uav_pads: 3}
  - {id: C, x: 17490, y: 1510, charges_uavs: false}

# Fleet order sets the MAVLink system id (1, 2, 3) and the default connection
# tcp:127.0.0.1:5760 + 10 i, like ArduPilot SITL instances.
vehicles:
  - {id: uav1, type: uav, start: B, battery_j: 287700, max_speed_mps: 16}
  - {id: uav2, type: uav, start: B, battery_j: 287700, max_speed_mps: 16}
  - {id: ugv1, type: ugv, start: B, battery_j: 25010000, max_speed_mps: 4.5, pads: 2}

# task_sites omitted: the roads sampled at most road_spacing_m apart (32 sites).

rules:
  off_pad_landing: false    # a waiting UAV hovers at Pe_a(0)
  landing_time_s: 30        # 0.5 min
  landing_energy_j: 7200
  takeoff_time_s: 6         # 0.1 min
  takeoff_energy_j: 4000
  ugv_charge_efficiency: 1.1  # J the UGV spends per J it delivers
  ugv_max_speed_docking_mps: 1.0   # while a UAV lands on or takes off from it
  ugv_max_speed_charging_mps: 3.0  # while it charges a UAV
  single_pad_operations: true      # one UAV lands or takes off at a time
  dock_radius_m: 30
  visit_radius_m: 50
  road_tolerance_m: 10

planner:
  time_step_s: 300          # gamma_d
  road_spacing_m: 1200
  grid_spacing_m: 1500
  uav_energy_levels: 100
  ugv_energy_levels: 1000
  compute_budget_s: 60
  step_s: 300               # gamma_step of the shrinking-horizon execution
  reserve_fraction: 0.0     # the paper plans to an empty battery; set a reserve for real flights
  solvers: [greedy, sortie]   # the paper's own chain is tdo,ao

mock:
  enabled: true

mqtt:
  url: null                 # e.g. mqtt://127.0.0.1:1883
