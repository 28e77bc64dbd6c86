# low_battery: starts at 40 %, a cold-battery sag takes 18 points at 20 s; below the 20 % reserve
# (supervisor.battery_reserve_pct) the drone cues "landing" and lands. A gust tests the hold meanwhile.
extends: default
description: battery sag below the reserve lands the drone
duration_s: 45.0
drone:
  battery_pct: 40.0
faults:
  - {kind: battery_sag, start_s: 20.0, drop_pct: 18.0, duration_s: 3.0}
  - {kind: wind_gust, start_s: 8.0, duration_s: 4.0, velocity_ned: [0.0, 2.0, 0.0], ramp_s: 1.0}
expect:
  outcome: landed
  failsafe: battery
