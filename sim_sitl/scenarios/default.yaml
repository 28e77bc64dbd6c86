# default: a 60 s walk in morning light with a stop, a speed change, a turn and a few obstacles.
# The VIP (1.70 m, hazard vest 0.63 m) starts at the origin heading north; the drone starts on the
# ground 3 m behind them. World frame NED, metres, seconds, degrees where a key says _deg.
name: default
description: 60 s walk with a stop, a speed change, a 30 deg turn and parked/standing obstacles
duration_s: 60.0
seed: 0
fps: 30.0
camera:                  # the Tello's camera (flight config section `camera`)
  width: 960
  height: 720
  fov_deg: 82.6
  pitch_rad: 0.0
drone:
  behind_m: 3.0          # start on the ground this far behind the VIP
  battery_pct: 100.0
world:
  vip:
    height_m: 1.70
    start: [0.0, 0.0]
    heading_deg: 0.0
  path:                  # walk | turn | stop | bend | sit, in order
    - {kind: walk, duration_s: 12.0, speed_mps: 1.0}
    - {kind: stop, duration_s: 5.0}                       # waits at a kerb
    - {kind: walk, duration_s: 10.0, speed_mps: 1.3}      # speeds up
    - {kind: turn, duration_s: 4.0, speed_mps: 1.0, angle_deg: 30.0}
    - {kind: walk, duration_s: 10.0, speed_mps: 0.8}      # slows down
    - {kind: walk, duration_s: 19.0, speed_mps: 1.1}
  obstacles:             # kind: car | bicycle | scooter | bystander; height_m = the instance's true height
    - {id: bicycle1, kind: bicycle, position: [7.0, 1.6], yaw_deg: 0.0, height_m: 0.95}
    - {id: car1, kind: car, position: [19.0, -3.0], yaw_deg: 0.0, height_m: 1.38}
    - {id: bystander1, kind: bystander, position: [40.0, 5.3], height_m: 1.75}
    - {id: scooter1, kind: scooter, position: [46.4, 14.1], yaw_deg: 30.0, height_m: 1.14}
  lighting:              # scene from t_s on, blended in over transition_s
    - {t_s: 0.0, scene: AM_Simple}
perception:
  depth:
    size: [640, 192]     # Monodepth2's mono_640x192, the common onboard model (1024x320 is the paper's)
faults: []               # see link_loss.yaml for the fault schema
expect:                  # checked by sim_sitl/expect.py (see its docstring for the outcome mapping)
  outcome: completed     # followed to the end, no failsafe landing (the run then ends landed_disarmed)
  min_time_in_band_frac: 0.95
