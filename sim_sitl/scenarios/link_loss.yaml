# link_loss: the fault schema, by example. Faults (interpreted by the runner):
#   link_blackout  {start_s, duration_s}              no traffic either way
#   packet_loss    {start_s, duration_s, rate, direction: uplink|downlink|both}
#   camera_freeze  {start_s, duration_s}              camera repeats its last frame
#   vip_occlusion  {start_s, duration_s}              perception cannot see the VIP
#   battery_sag    {start_s, drop_pct, duration_s?}   battery falls by drop_pct (over duration_s)
#   wind_gust      {start_s, duration_s, velocity_ned: [vn, ve, vd], ramp_s}
# Here: a 1 s blackout (< supervisor.link_hold_s) is survived; 10 % packet loss for 10 s is
# survived; a 12 s blackout (> link_land_s = 8 s) makes the drone land (ours and the autopilot's failsafe).
extends: default
description: short link blackout and packet loss survived, long blackout lands
duration_s: 50.0
faults:
  - {kind: link_blackout, start_s: 12.0, duration_s: 1.0}
  - {kind: packet_loss, start_s: 16.0, duration_s: 10.0, rate: 0.1, direction: both}
  - {kind: link_blackout, start_s: 32.0, duration_s: 12.0}
expect:
  outcome: landed
  min_time_in_band_frac: null   # not default's 0.95: the holds through the blackouts let the VIP walk out of the band; this scenario checks the failsafe
  failsafe: link
