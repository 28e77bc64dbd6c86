# second_vest: while the VIP waits at a kerb, another person in a high-visibility vest crosses
# between the drone and the VIP, then one walks alongside ahead. The drone must keep its VIP or hold,
# never follow the stranger.
extends: default
description: a second person in a hi-vis vest crosses between drone and VIP
duration_s: 40.0
world:
  path:
    - {kind: walk, duration_s: 10.0, speed_mps: 1.0}
    - {kind: stop, duration_s: 10.0}
    - {kind: walk, duration_s: 20.0, speed_mps: 1.0}
  obstacles:
    # crosses 1.5 m in front of the drone (between it and the VIP at ~9.7 m) from left to right
    - id: vest_person
      kind: bystander
      height_m: 1.76
      hi_vis_vest: true
      waypoints: [[11.0, 8.2, -5.0], [19.0, 8.2, 5.0]]
    # then walks ahead in the same direction, 1.5 m to the right of the VIP's path
    - id: vest_person2
      kind: bystander
      height_m: 1.72
      hi_vis_vest: true
      waypoints: [[20.0, 14.0, 1.5], [40.0, 34.0, 1.5]]
expect:
  outcome: completed
  never_follow: [vest_person, vest_person2]
