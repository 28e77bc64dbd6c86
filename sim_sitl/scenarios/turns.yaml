# turns: right-angle turns both ways and a U-turn, with walking turns and turns on the spot.
extends: default
description: 90 deg turns left and right, a U-turn on the spot, walking arcs
duration_s: 60.0
world:
  path:
    - {kind: walk, duration_s: 8.0, speed_mps: 1.0}
    - {kind: turn, duration_s: 4.0, speed_mps: 0.8, angle_deg: 90.0}    # right, walking
    - {kind: walk, duration_s: 8.0, speed_mps: 1.0}
    - {kind: turn, duration_s: 4.0, speed_mps: 0.8, angle_deg: -90.0}   # left, walking
    - {kind: walk, duration_s: 6.0, speed_mps: 1.2}
    - {kind: turn, duration_s: 5.0, speed_mps: 0.0, angle_deg: 180.0}   # U-turn on the spot
    - {kind: walk, duration_s: 10.0, speed_mps: 1.0}
    - {kind: turn, duration_s: 3.0, speed_mps: 1.0, angle_deg: -45.0}
    - {kind: walk, duration_s: 12.0, speed_mps: 1.0}
  obstacles:
    - {id: car1, kind: car, position: [10.5, 12.0], yaw_deg: 90.0, height_m: 1.56}
