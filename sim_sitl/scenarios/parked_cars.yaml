# parked_cars: adversarial's walk (a bend, a sit) past two cars parked close beside the path, the case a box
# places worst: the car on the left is parallel to the path, its side 1.3 m from it (its box edge towards the
# path is its far front corner); the one on the right is turned 10 deg, its rear corner about 0.9 m from the
# path (there the box edge is its near corner). The bystander stays at the frame edge as in adversarial.
extends: adversarial
description: adversarial's walk past a parked car 1.3 m from the path and an angled one 0.9 m from it
world:
  obstacles:
    - {id: bystander_edge, kind: bystander, position: [15.4, 2.2], height_m: 1.75}
    - {id: car1, kind: car, position: [24.0, -2.2], height_m: 1.38}
    - {id: car2, kind: car, position: [29.5, 2.2], yaw_deg: 10.0, height_m: 1.50}
expect:
  outcome: completed
  min_time_in_band_frac: 0.95
