# The exo: hardware, gains, limits, gait/speed model, simulation. Checked by the one loader.
# Every key must be here: a key or section missing is an error naming it (a file cut short
# never runs on defaults). A copy of your own must name every key too.
device_id: exo1

motors:
  backend: simulated      # simulated = the simulated exo in this process; can = the AK80-9s on can.* (the SBC)

can:                      # the bus of motors.backend: can
  interface: socketcan    # socketcan on the SBC; socketcand = CAN over TCP (`exo motors simulate`)
  channel: can0
  connect_timeout_s: 2.0  # socketcand only: s for the server to accept and answer each step of its greeting
  host: 127.0.0.1         # socketcand only: the server's address
  port: 29536             # socketcand only: the server's TCP port
  bitrate: 1000000
  master_id: 0
  left_motor_id: 1
  right_motor_id: 2
  left_direction: 1       # +1: the motor's positive turn is the hip's flexion; -1: mounted mirrored (`exo motors check`)
  right_direction: 1
  p_max: 12.5             # rad   firmware-dependent ranges of the MIT protocol
  v_max: 50.0             # rad/s
  t_max: 18.0             # Nm
  kp_max: 500.0
  kd_max: 5.0

dynamics:                 # paper Table 2
  inertia: 0.0156         # M, kg m^2
  damping: 0.0            # C
  gravity: 0.879          # G(q) = 0.879 sin q, Nm

control:
  rate_hz: 1000
  realtime_priority: 0    # SCHED_FIFO priority of the control thread on the SBC (e.g. 50); 0 = normal
  cpu_affinity: []        # CPUs of the control thread in real time, e.g. [3] with isolcpus=3 on the SBC; [] = any
  cpu_latency_us: 0       # /dev/cpu_dma_latency request while running in real time (0: idle CPUs poll); null = none
  fit_thread: true        # real time: stride fits' numpy part in a helper thread, applied by a later tick; false = in the tick
  kp: 1.0                 # paper 0.5 (see README: measured choice)
  kd: 0.0                 # paper 0.005 s
  ndob_x: 0.07            # paper 0.3 (faster observer: lags 1.1 ms against 4.7; 0.05 and below stepped past the limiter in a stumble, docs/decisions/outdoor-walks.md)
  ndob_velocity: stride   # stride: NDOB velocity = stride model + 8 Hz low-pass of the rest | measured (paper)
  ndob_residual_cutoff_hz: 8
  learning_gain: 0.5      # stride-to-stride learning of the repeating torque error; 0 = off (paper)
  learning_harmonics: 8
  learning_delay_s: 0.003
  learning_limit_nm: 1.5
  learning_observer: motor_velocity  # the learning learns tau_d minus: a second NDOB on the motor's velocity | control (the control's own estimate)
  learning_ndob_x: 0.03   # X of that NDOB, at most 0.1: it lags X M = 0.47 ms (0.07: 0.063 Nm at 1.4 m/s, 0.3: 0.197; docs/decisions/outdoor-walks.md)
  acceleration_feedforward: stride  # stride | encoder (paper: M qddot from the filtered encoder) | none
  stride_harmonics: 6     # the stride model of the hip angle: Fourier harmonics
  stride_lead_s: 0.002    # evaluated this far ahead (reply one tick old, command acts over the next)
  stride_blend: 1.0       # weight of the newest stride
  angle_cutoff_hz: 40
  velocity_cutoff_hz: 150   # the NDOB low-passes anyway; a slower filter delays its M qddot term
  acceleration_cutoff_hz: 15
  error_rate_cutoff_hz: 30
  filter_order: 2
  profile_transition_s: 0.3   # a newly applied profile fades in over this time (no torque jumps)
  profile_positive: extension   # a positive profile torque (b1 > 0 early in stance) is: extension (tau_d = -profile, the paper) | flexion

actuator:
  gear_ratio: 9
  torque_constant: 0.89   # Nm/A, i = u / (Kt N)
  continuous_torque: 9.0  # Nm
  peak_torque: 15.0       # Nm (motor peak 22; software cap)
  peak_duration_s: 2.0
  rate_limit_nm_s: 600
  release_rate_nm_s: 2000
  max_temperature_c: 80

safety:
  reply_timeout_s: 0.010   # a motor silent this long is a fault (torque zero within 20 ms)
  command_link_timeout_s: 0.5
  shutdown_ramp_s: 0.2
  max_joint_angle_rad: 1.6
  fault_reset_plausible_s: 5.0   # implausible motor replies: a reset clears them after this many s of plausible ones
  max_joint_speed_rad_s: 20.0   # a reply implying a faster hip is implausible (forged or broken): a fault
  frozen_joint_s: 2.0     # one hip still while the other walks this long, while assisting: a fault
  max_tick_gap_s: 0.1     # two ticks further apart than this (the loop stalled): a fault
  stall_test_signal: false   # commissioning only: SIGUSR1 stalls the loop 5 s (watchdog restart test)

gait:
  speed_a: 7.2            # v = A exp(K T_cycle) + B (paper)
  speed_b: 0.2
  speed_k: -2.0
  hysteresis_rad: 0.04
  reference_time_constant_s: 2.0
  event_phase_pct: 25.0
  min_cycle_s: 0.6
  max_cycle_s: 2.5
  average_cycles: 4
  change_threshold_pct: 6.0   # a cycle this far (%) from the average restarts it (change of pace)
  right_phase_offset_pct: null   # null = (a3 - a1) %, as the paper; e.g. 50 for a fixed half cycle
  walking_gate: true      # assist only while walking is recognized; false = whenever a phase is known (paper)
  resume_strides: 3       # recognized strides (both legs) before assistance resumes
  resume_ramp_cycles: 1.0 # cycle times over which assistance ramps in after a start
  min_stride_range_rad: 0.2   # hip range a recognized stride needs
  stop_after_cycles: 0.9  # cycle times without a gait event that are a stop
  still_velocity_rad_s: 0.25  # a hip slower than this is still
  still_s: 0.3            # both hips still this long is a stop
  stop_fade_s: 0.15       # assistance fades to zero over this after a stop
  stop_bound_s: 1.0       # command zero at most this long after the last gait event
  irregular_stride_pct: 15.0  # a cycle this far from the recent median is irregular (kept out of the models)
  phase_correction_cycles: 0.25   # share of a cycle over which a phase jump is taken out; 0 = jumps (paper)
  speed_estimator: cadence    # cadence = eq. 24 on the averaged cycle time (paper) | stride | fused
  speed_overrun: true         # cadence / stride: a cycle outlasting the estimate's brings the speed down while walked (false: paper)
  speed_overrun_margin_pct: 3.0   # %, ... once it is this much longer (the cadence varies ~1 % stride to stride)
  speed_overrun_recovery_mps2: 1.0  # m/s^2, then the speed rises back to the estimate's at most this fast (no step)
  # fused (exo_daemon.gait.speed_fusion): v = w0 + wT (A exp(K T) + B) + wR range + wP peak flexion velocity,
  # per cycle ending at each crossing of the reference (4 per stride), through a Kalman filter on speed and rate.
  # The weights, range_* and slope_speed_*: `exo daemon calibrate rows.csv --fusion` on a treadmill recording;
  # hip_flat_mean_rad, slope_mean_rad_per_grade and slope_cadence_* (every estimator's) from any calibration of
  # one (the per-grade ones from rows recorded with --grade). Shipped: the simulated wearer's figures.
  fusion_bias_mps: -0.1653    # w0, m/s
  fusion_cadence: 0.7349      # wT
  fusion_range_mps_rad: 0.4633  # wR, m/s per rad of hip range
  fusion_swing_m_rad: 0.0676  # wP, m/s per rad/s of peak flexion velocity
  range_at_rest_rad: 0.3960   # r0 in the wearer's hip range = r0 + r1 v
  range_per_mps_rad: 0.3244   # r1, rad per m/s (0 = no consistency test)
  fusion_consistency_mps: 0.25    # a cycle whose cadence and range speeds differ more is irregular (curb, stumble)
  speed_accel_mps2: 0.3       # how quickly the estimate's rate may change (white jerk, m/s^2 per sqrt(s))
  speed_obs_sd_mps: 0.05      # one cycle's observation, standard deviation
  slope_correction: true      # take the grade the mean hip angle shows out of the speed (every estimator)
  hip_flat_mean_rad: 0.0584   # the wearer's mean hip angle on flat ground, assisted
  slope_mean_rad_per_grade: 1.1987  # its rise per unit grade (rise / run) uphill; 0 = slopes not seen
  slope_speed_up: 2.6354      # fused: the fused flat model's fractional over-reading per unit grade, uphill
  slope_speed_down: 0.7187    # and downhill
  slope_cadence_up: 2.3679    # cadence / stride: the paper's model's over-reading per unit grade, uphill
  slope_cadence_down: 1.3896  # and downhill
  slope_strides: 3            # cadence / stride: the grade is the median mean hip angle of this many strides

simulation:
  strap_stiffness: 200.0
  strap_damping: 1.0
  stride_cv: 0.01
  velocity_noise: 0.02
  current_lag_s: 0.0005
  seed: 0
  route_m: 800
  ambient_c: 25.0
  thermal_resistance: 2.0 # K/W
  thermal_capacity: 150.0 # J/K
  winding_resistance: 0.17   # ohm
  physics_substeps: 4
  motor_command_timeout_s: 0.1   # the motor firmware's own CAN timeout
  walk: treadmill         # `exo daemon run` on the simulated exo: treadmill | route
  speed_mps: 1.0          # the treadmill's speed for `exo daemon run` on the simulated exo
  realtime_motors: process    # real time: motors in a child process | thread
  motors_poll_s: 0.0      # 0 = the motors' process blocks on the bus (cheapest)
  realtime_transport: datagram   # datagram (can_frame on a Unix socket pair) | socketcand (TCP)

safe_bounds:              # the profiles this exo accepts at all (a in % of the gait cycle, b in Nm)
  a1: [3.0, 25.0]
  b1: [0.0, 10.0]
  a2: [26.0, 48.0]
  b2: [-3.0, 5.0]
  a3: [50.0, 85.0]
  b3: [-15.0, -4.0]

network:                  # Zenoh
  enabled: true
  mode: peer              # embedded default: peer on loopback, no router needed
  listen: ["tcp/127.0.0.1:7447"]   # field: e.g. ["tcp/0.0.0.0:7447"] or connect to a router
  connect: []
  multicast_scouting: false
  lease_ms: 3000          # a dead Wi-Fi link is noticed within this (zenoh default 10 s)
  zenoh_config: null      # a zenoh JSON5 file merged first (TLS, user/password)
  telemetry_rate_hz: 30   # batches per second (the panel redraws on each: >= 20 Hz with margin)
  telemetry_every: 5      # one sample per 5 ticks: 200 samples/s at 1 kHz
  telemetry_queue: 4000
  status_rate_hz: 5
  remote_rate_hz: 25      # the remote stream for viewers over the internet (remote/telemetry), 0: none
  remote_batch_hz: 5      # its batches per second: 25 Hz in 5 batches is about 2 KiB/s
  recordings_folder: null # on-exo recordings the laptop may fetch (`exo recording fetch`); null: the folder of --record's file
  record_every_run: false # true: `exo daemon run` records each run into recordings_folder (<device_id>-<UTC start>.mcap)
  recordings_keep_mb: 4000 # MB: each run's start removes this exo's oldest run recordings beyond it (~70 h of walks); null: none removed
  recordings_min_free_mb: 1000 # MB: ... and until the disk has this much free (the system, and the day's run); 0: no floor
  on_laptop_lost: table   # table | off: what a trial falls back to when the laptop vanishes
  session_lease_s: 10     # a session's lease lasts this long unless its holder renews it
