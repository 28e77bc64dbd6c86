# obstacles: every class twice (the paper's instance heights, §5.4) beside a slow straight walk, so
# each passes the drone at 2-4 m and the VIP in the imminent (<= 1.5 m) and caution (1.5-5.5 m) bands.
extends: default
description: each obstacle class at the paper's heights, passed at 1.2 m (imminent) and 3 m (caution)
duration_s: 60.0
world:
  path:
    - {kind: walk, duration_s: 60.0, speed_mps: 0.8}
  obstacles:
    # lateral 1.2 m from the path: imminent when the VIP passes
    - {id: bystander1, kind: bystander, position: [6.0, 1.2], height_m: 1.75}
    - {id: bicycle1, kind: bicycle, position: [12.0, -1.2], height_m: 0.95}
    - {id: scooter1, kind: scooter, position: [18.0, 1.3], height_m: 1.14}
    - {id: car1, kind: car, position: [25.0, -2.2], height_m: 1.56}
    # lateral ~3 m: caution only
    - {id: bystander2, kind: bystander, position: [30.0, -3.0], height_m: 1.76}
    - {id: bicycle2, kind: bicycle, position: [34.0, 3.0], yaw_deg: 90.0, height_m: 1.18}
    - {id: scooter2, kind: scooter, position: [38.0, -3.2], height_m: 1.25}
    - {id: car2, kind: car, position: [43.0, 4.0], height_m: 1.38}
    # lateral 7 m: outside every band (a hazard here is a false alarm)
    - {id: car3, kind: car, position: [20.0, 7.0], height_m: 1.45}
