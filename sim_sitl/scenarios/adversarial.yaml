# adversarial (paper §5.2.3, Fig. adversarialimages): the VIP bends, later sits, and a bystander
# stands close beside the VIP's stop so the frame edge truncates them.
extends: default
description: VIP bends and sits; a bystander truncated at the frame edge
duration_s: 45.0
world:
  path:
    - {kind: walk, duration_s: 8.0, speed_mps: 1.0}
    - {kind: bend, duration_s: 5.0}       # picks something up
    - {kind: walk, duration_s: 8.0, speed_mps: 1.0}
    - {kind: sit, duration_s: 8.0}        # sits on a low wall
    - {kind: walk, duration_s: 16.0, speed_mps: 1.0}
  obstacles:
    # ~0.3 m behind the VIP's sitting spot and 2.2 m to the right: across the drone's frame edge
    - {id: bystander_edge, kind: bystander, position: [15.4, 2.2], height_m: 1.75}
    - {id: car1, kind: car, position: [24.0, -3.0], height_m: 1.38}
