# NeoFlight flight configuration: the annotated defaults.
# Every key is optional; a missing key takes the value shown here. Units are SI
# (metres, seconds, radians) unless the key names another (fov_deg, *_px, *_pct).
# Check a file with:  neo-flight config check FILE

camera:
  source: "0"            # device index, video file, URL (rtsp://, udp://), image folder, or "tello"
  width: 960             # frame size the camera delivers, px (Tello: 960x720)
  height: 720
  fov_deg: 82.6          # field of view along fov_axis (Tello: 82.6 deg diagonal -> ~683 px focal)
  fov_axis: diagonal     # diagonal | horizontal | vertical
  fx: null               # explicit intrinsics (px) win over the FoV when fx is set
  fy: null
  cx: null
  cy: null
  pitch_rad: 0.0         # camera pitch below the horizon, rad, positive down (Tello: level)
  fps: 30.0
  read_timeout_s: 1.0    # no frame for this long = stale stream

models:                  # never downloaded: paths to ONNX files you bring (see README)
  detector: null         # object detector (YOLOv8/YOLO11 export, YOLOX, FastestDet); null = no obstacles
  detector_layout: auto  # auto | yolov8 | yolox | fastestdet
  detector_input_size: null
  detector_conf: 0.25
  detector_iou: 0.45
  depth: null            # Monodepth2 or MiDaS-style ONNX; null = Neo disabled
  depth_kind: monodepth2 # monodepth2 (sigmoid disparity) | midas (relative inverse depth) | pydnet (NHWC disparity)
  depth_min_m: 0.1       # Monodepth2's disparity-to-depth range
  depth_max_m: 100.0
  depth_input_width: null      # pydnet kind: input width (multiple of 64), height from the aspect; null = 640x192 px at the aspect (1280x720 -> 448x256)
  depth_stereo_constant: 0.54  # pydnet kind: stereo baseline (m) of the training pairs, the net's own scale (KITTI 0.54)
  depth_interval_s: 0.0        # run the depth net at most this often (0 = every frame); estimates carry the map's age
  depth_thread: false          # run the depth net in its own thread at its own rate (newest frame)
  detector_tile_px: 0          # tiled detection for small obstacles: tile side in frame px (0 = off)
  detector_tile_overlap: 0.25  # overlap of neighbouring tiles (fraction of the tile)
  detector_tile_interval_s: 0.2  # each tile once per this interval, spread over the frames (0 = all, every frame); the whole frame runs every frame
  vip_detector: vest     # vest: colour detector, needs no weights | detector: a VIP class of the detector
  vip_class: vip
  reid: null             # person re-identification ONNX (optional identity check)
  reid_threshold: 0.9    # cosine similarity to the enrolled VIP (retail-0288: same person 0.98-1.00, others 0.53-0.87)
  providers: [CPUExecutionProvider]
  threads: null          # onnxruntime intra-op threads; null = onnxruntime's choice
  worker: true           # run perception in a worker thread (real time)

vest:                    # hazard-vest colour thresholds, OpenCV HSV (H 0-179, S/V 0-255)
  hsv_ranges:            # [h_lo, s_lo, v_lo, h_hi, s_hi, v_hi]; tune with: neo-flight tune-vest IMAGE
    - [22, 110, 120, 42, 255, 255]   # fluorescent yellow
    - [5, 140, 140, 20, 255, 255]    # fluorescent orange
  min_area_px: 60
  min_fill: 0.35         # blob area / box area
  aspect_min: 0.5        # vest box height / width
  aspect_max: 3.0
  morph_kernel_px: 5
  vest_height_m: 0.63    # the paper's vest
  max_width_px: 640      # vest search runs on the frame downscaled to at most this width
  max_candidates: 5      # ranked vest candidates kept per frame
  min_taper: 0.45        # fill of the emptier end third over the fuller one (rejects cones)
  min_side_px: 12        # smallest vest box side

estimation:
  calibration_file: null # YAML from `neo-flight calibrate`; overrides the numbers below
  vip_methods: [regression, neo, geometric, vest_width]   # vest_width: learned vest width, robust to bending
  obstacle_methods: [neo, geometric]
  regression: null       # {a, b, c, intercept} on the vest box in frame px; from calibration
  regression_features: [w, h, area]
  focal_px: null         # null = from the camera intrinsics
  neo_m: null            # Neo d = m * score + s; from calibration
  neo_s: null
  normalization: lt      # center | five_point_uniform | five_point_center_weighted | disc | ring | lt | median | mean
  percentile: 10.0       # LT: mean of the nearest percentile of the box's scores
  stride: 2              # pixel sampling stride inside boxes (every 2nd row and column)
  class_heights: {}      # overrides of the Geometric class-height table, m
  recalibration:         # paper Algorithm 1
    enabled: true
    window: 5            # w: 1 FPS detection window
    window_s: 5.0        # w': seconds of recent frames to refit on
    alpha: 0.75          # weight of the original samples
    tau: 0.30            # m: mean |d_ref - d_neo| that triggers a refit
    fps: 30.0
    seed: 0
  blur_threshold: 15.0   # Laplacian variance of the VIP box below this = blurred frame
  reference_jump: 0.25   # relative jump of the VIP box aspect/height that marks bend/sit/truncation
  vest_width_window: 450       # vest-width samples kept (15 s at 30 FPS)
  vest_width_min_samples: 30   # samples before the vest-width source reads
  vest_width_aspect_tol: 0.08  # vest aspect within this of its median = standing (a width sample)
  doubt_foreshortening: 0.15   # vest aspect this far below its standing baseline: the height sources in doubt for `nearest`

filter:                  # VIP distance Kalman filter (constant velocity)
  accel_psd: 0.5         # white-acceleration spectral density, m^2/s^3
  variance_regression: 0.01   # m^2, per-source measurement variance
  variance_neo: 0.04
  variance_geometric: 0.02
  variance_vest_width: 0.03   # the vest-width source (estimation/vest_width.py)
  gate_chi2: 9.0         # Mahalanobis gate, 1 dof (9 = 3 sigma)
  reinit_after: 30       # consecutive rejected frames of every source (1 s at 30 FPS) before re-initialising on the VIP
  t_coast: 0.5           # s without an accepted measurement -> coasting
  t_lost: 3.0            # s -> lost
  max_variance: 2.5      # m^2 -> lost (2.5 lets a 2 s dropout coast until t_lost)
  nearest_window_s: 1.0  # window of the nearest credible distance
  initial_rate_variance: 1.0
  nearest_floor_ratio: 0.5     # readings below this share of the filtered distance are not credible for `nearest`
  unreliable_variance_scale: 4.0  # variance multiplier for measurements flagged unreliable (bend/sit/truncation)
  doubt_variance_scale: 100.0  # and for a height reading that may read far while the heights are in doubt beside the width or Neo
  depth_age_sigma_mps: 1.0     # Neo on a depth map `age` s old: variance + (this * age)^2
  nearest_neo: unwitnessed     # Neo counts for `nearest` only where no box source kind or witness stands; corroborated: while
                               # the height sources are in doubt; always: it always counts
  stop_witness: true           # heights in doubt: `nearest` also counts the VIP stopped where the doubt began
  neo_doubt_fraction: 0.8      # height sources in doubt while this share of their frames of the last window was flagged,
  neo_doubt_window_s: 0.5
  neo_doubt_consecutive: 5     # or this many frames in a row (a bend's onset)
  neo_doubt_hold_s: 1.0        # s Neo keeps counting after the doubt (corroborated)

vehicle:                 # the airframe's velocity response, for the stopping envelope (controllers/envelope.py)
  velocity_tau_s: 0.83   # s to 63 % of a velocity step (real ArduCopter SITL, speedup 1: 0.83 s)
  max_decel_mps2: 1.2    # m/s^2: with velocity_tau_s the S_stop model bounds ArduCopter's measured stops (0.3-2 m/s) by >= 8 %

perception:
  max_latency_s: 0.5     # s: an estimate older than this (capture to command) is not acted on: hold + cue

follow:
  d_min: 2.0             # m; the paper's safety bounds: d_min >= 2, d_max <= 4
  d_max: 4.0
  d_target: 3.0
  vip_height_m: 1.7
  visible_fraction: 0.6666666666666666  # the upper 2/3 of the VIP must be in view
  h_near: null           # h' (drone height - VIP height) at d_min; null = derived from the FoV band
  h_far: null            # h' at d_max; a line outside the band is rejected at load
  kp: 0.8
  ki: 0.05
  kd: 0.2
  integral_limit: 1.0
  feed_forward: 1.0      # share of the VIP's speed fed forward
  kp_alt: 1.0
  yaw_kp: 1.5
  max_speed: 2.0         # m/s: outpaces a brisk 1.4 m/s walker with margin
  max_accel: 1.5         # m/s^2
  max_vz: 0.5
  max_yaw_rate: 0.8      # rad/s
  backoff_speed: 0.5     # m/s when closer than d_min (the drone cannot see behind itself)
  backoff_max_m: 1.5     # at most this much retreat, then hold
  coast_grace_s: 0.3

safety:
  zones:
    imminent_m: 1.5      # obstacle-to-VIP distance bands (paper §2); edges inclusive
    caution_m: 5.5
    hysteresis_m: 0.2
    enter_k: 2           # raise after k of the last n frames
    enter_n: 3
    clear_frames: 5      # clear after this many frames without it (a count; old name clear_m still loads, deprecated)
    corridor_width_m: null  # optional path corridor; off-path obstacles are not cued imminent
    match_radius_m: 1.0
    method: neo          # which estimator places obstacles
    ahead_half_width_m: 0.5  # within this lateral offset of the VIP's path an obstacle is "ahead"
    vip_hold_s: 1.0      # VIP unseen: keep its last position this long, then no hazards are measured
    confirm_score: 0.5   # a track becomes a hazard only once a detection of it scored this much
  cues:
    repeat_interval_s: 4.0
    min_gap_s: 1.5
    speech: true         # espeak-ng when installed, else a WAV tone pattern
    tone_fallback: true
    tone_dir: null
    gcs_text: true       # STATUSTEXT to the ground station
    voice: en
    imminent_repeat_s: 2.0   # a standing imminent hazard is repeated at most this often
    speech_rate_wps: 2.9     # words per second, to estimate when an utterance ends
  supervisor:
    takeoff_altitude_m: 1.5
    vip_lost_land_s: 8.0
    acquire_timeout_s: 20.0
    link_hold_s: 1.5
    link_land_s: 8.0
    battery_reserve_pct: 20.0
    # pack voltage rule (the percentage of a current-counting monitor never shows a sag): land when the pack
    # stays below battery_low_cell_v a cell for battery_low_voltage_s; refuse take-off when it already is
    battery_low_cell_v: 3.5   # V a cell: ArduPilot Copter's BATT_LOW_VOLT default 10.5 V on 3S; null: no voltage rule
    battery_cells: null       # cells in series (3 = ArduPilot SITL's 12.6 V pack); null: voltage rule off (not guessed)
    battery_low_voltage_s: 10.0  # debounce for load spikes, like ArduPilot's BATT_LOW_TIMER (10 s)
    geofence_radius_m: 100.0
    geofence_alt_m: 10.0
    stop_endpoint: "udp:127.0.0.1:14650"   # send the datagram STOP here to land
    stop_key: true       # a keypress in the CLI stops and lands
    cue_lead_s: 2.0      # cue "taking off" / "landing" this long before acting
    land_wait_max_s: 15.0  # landing waits to stop with the VIP >= d_min away, at most this long
    stopped_speed_mps: 0.3
    geofence_land_s: 10.0  # outside the geofence: hold, then land after this long
    takeoff_timeout_s: 30.0
    # leaving these modes after being in them is a pilot override (empty list: no mode check)
    commanded_modes: [GUIDED, GUIDED_NOGPS, OFFBOARD, LAND, AUTO.LAND, TAKEOFF, AUTO.TAKEOFF, AUTO.LOITER]  # PX4 hold / end of take-off

link:
  kind: mavlink          # mavlink | tello
  url: "udpin:0.0.0.0:14540"   # mavutil string: udpin:, udpout:, tcp:, serial device
  autopilot: auto        # auto | ardupilot | px4
  system_id: 1           # our system id (same as the vehicle's; the GCS keeps 255)
  component_id: 191      # MAV_COMP_ID_ONBOARD_COMPUTER: never masks the GCS heartbeat
  target_system: 1       # the vehicle's system id (PX4 SITL instance N: N+1); auto = the first vehicle heard
  heartbeat_timeout_s: 3.0
  command_expiry_s: 0.5  # a velocity command older than this is never re-sent
  guided_timeout_s: 0.1  # firmware's hold on our last setpoint (GUID_TIMEOUT; PX4 COM_OF_LOSS_T >= 0.5), set at connect
  stream_hz: 10.0        # setpoint stream rate (>= 10 Hz)
  signing_key: null      # MAVLink 2 signing passphrase; never logged
  tlog: null             # path of a .tlog of every message
  connect_timeout_s: 30.0
  arm_timeout_s: 60.0
  tello_host: 192.168.10.1
  tello_command_port: 8889
  tello_state_port: 8890 # 0 = any free port
  tello_bind_host: 0.0.0.0
  mavlink:               # the MAVLink link's protocol timers
    telemetry_hz: 10.0   # rate asked of the autopilot for each telemetry message
    command_timeout_s: 1.0     # wait for a COMMAND_ACK before sending again
    command_retries: 3
    mode_timeout_s: 3.0  # a mode change the heartbeat does not show within this long fails
    arm_retry_interval_s: 1.0  # between arming attempts while pre-arm checks refuse
    px4_prestream_s: 1.0 # PX4: zero setpoints this long before asking for OFFBOARD
    startup_grace_s: 5.0 # after connect, a mode that falls back by itself is asked again
    reconnect_backoff_max_s: 5.0  # longest wait between reconnect attempts
  tello:                 # the Tello SDK link's timers (expiry, stream rate, state timeout: the keys above)
    local_command_port: 0      # UDP port commands leave from (0 = any free port)
    response_timeout_s: 1.0    # wait for a command's answer
    retries: 3           # re-sends of an unanswered idempotent command
    keepalive_s: 5.0     # `command` after this long without one (0 = never; < 15 s, the Tello's auto-land)
    keepalive_window_s: 10.0   # keep-alives only while the mission called the link this recently
    takeoff_timeout_s: 20.0
    land_timeout_s: 20.0
    evidence_s: 2.5      # time for the state to show an unanswered take-off or move started
    motor_stop_s: 2.5    # motor timer stopped this long at zero height: it landed by itself

recorder:
  out_dir: flights
  save_frames: false
