# A tiny scenario for hand-built plans: one bent road, one depot, three task sites.
# Road R runs east from depot D at (100, 100) to a corner at (1100, 100), then north.
scenario: tiny
origin: {lat: 39.5, lon: -76.7, alt: 0.0}
map: {x_min: 0, x_max: 2000, y_min: 0, y_max: 2000}
roads:
  - id: R
    points: [[100, 100], [1100, 100], [1100, 1100]]
depots:
  - {id: D, x: 100, y: 100}
task_sites:
  - {id: s1, x: 600, y: 100}
  - {id: s2, x: 1100, y: 100}
  - {id: s3, x: 1100, y: 600}
vehicles:
  - {id: uav1, type: uav, start: D, battery_j: 287700, max_speed_mps: 16}
  - {id: uav2, type: uav, start: D, battery_j: 287700, max_speed_mps: 16}
  - {id: uav3, type: uav, start: D, battery_j: 287700, max_speed_mps: 16}
  - {id: ugv1, type: ugv, start: D, battery_j: 25010000, max_speed_mps: 4.5, pads: 2}
rules:
  dock_radius_m: 30
  visit_radius_m: 50
  road_tolerance_m: 10
