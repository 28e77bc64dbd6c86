# turns: right-angle turns both ways, walking and on the spot. No U-turn: a VIP who turns round walks
# back under a drone that cannot see behind itself; the stack holds and backs off 1.5 m at most, it does
# not fly round the VIP (see the follow-mission issue note).
extends: default
description: 90 deg turns left and right, a right angle on the spot, walking arcs
duration_s: 60.0
world:
  path:
    - {kind: walk, duration_s: 8.0, speed_mps: 1.0}
    - {kind: turn, duration_s: 4.0, speed_mps: 0.8, angle_deg: 90.0}    # right, walking
    - {kind: walk, duration_s: 8.0, speed_mps: 1.0}
    - {kind: turn, duration_s: 4.0, speed_mps: 0.8, angle_deg: -90.0}   # left, walking
    - {kind: walk, duration_s: 6.0, speed_mps: 1.2}
    - {kind: turn, duration_s: 3.0, speed_mps: 0.0, angle_deg: 90.0}    # right angle on the spot (a kerb corner)
    - {kind: walk, duration_s: 10.0, speed_mps: 1.0}
    - {kind: turn, duration_s: 3.0, speed_mps: 1.0, angle_deg: -45.0}
    - {kind: walk, duration_s: 12.0, speed_mps: 1.0}
  obstacles:
    - {id: car1, kind: car, position: [15.0, 14.6], yaw_deg: 0.0, height_m: 1.56}   # parked beside the second northward leg
