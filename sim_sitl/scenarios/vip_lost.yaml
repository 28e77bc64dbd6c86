# vip_lost: perception loses the VIP twice. A 1.5 s occlusion (a passing van) is coasted through;
# a 15 s one (> supervisor.vip_lost_land_s = 8 s) must give "guidance lost" + hold, then a landing.
extends: default
description: short VIP occlusion survived, long one holds then lands
duration_s: 45.0
faults:
  - {kind: vip_occlusion, start_s: 10.0, duration_s: 1.5, note: "coasted"}
  - {kind: vip_occlusion, start_s: 22.0, duration_s: 15.0, note: "hold, then land"}
expect:
  outcome: landed
  min_time_in_band_frac: null   # not default's 0.95: while the VIP is hidden the drone holds and the VIP walks out of the band; this scenario checks the failsafe
  failsafe: vip_lost
