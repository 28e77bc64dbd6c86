# dead_stop: a brisk 1.4 m/s walk that stops dead (10 m/s^2, a person halting at a kerb) four times.
# The hard case for the 2 m rule under delay: the drone learns of each stop one perception latency
# late and then needs its own response time to stop (controllers/envelope.py). Flown over a grid of
# perception.latency_s x drone.velocity_tau_s by tests/test_dead_stop.py; the README has the table.
extends: default
description: brisk 1.4 m/s walk stopping dead four times (the 2 m rule under delay)
duration_s: 45.0
drone:
  velocity_tau_s: 0.35     # the simulated vehicle's response (the grid varies it: 0.15, 0.35, 0.8 s)
world:
  vip:
    max_accel: 10.0        # stops (and starts) dead
  path:
    - {kind: walk, duration_s: 8.0, speed_mps: 1.4}
    - {kind: stop, duration_s: 4.0}
    - {kind: walk, duration_s: 6.0, speed_mps: 1.4}
    - {kind: stop, duration_s: 3.0}
    - {kind: walk, duration_s: 5.0, speed_mps: 1.4}
    - {kind: stop, duration_s: 4.0}
    - {kind: walk, duration_s: 6.0, speed_mps: 1.4}
    - {kind: stop, duration_s: 3.0}
    - {kind: walk, duration_s: 6.0, speed_mps: 1.4}
  obstacles: []
expect:
  outcome: completed
  min_time_in_band_frac: null   # falls with latency and vehicle lag (README table); the 2 m rule is what counts
