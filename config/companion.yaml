# usv-companion service settings (issue 4). Paths are relative to this file.
# On the boat: /etc/usv-companion/companion.yaml, with the other files beside it.
companion:
  link: udpout:127.0.0.1:14540   # autopilot link: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, serial:DEV:BAUD
  sysid: 1                       # the vehicle's system id (the companion shares it)
  compid: 191                    # MAV_COMP_ID_ONBOARD_COMPUTER
  autopilot_compid: 1            # the autopilot's component id
  autopilot: auto                # auto (from its HEARTBEAT) | ardupilot | px4 | generic (docs/autopilots.md)
  engage_mode: auto              # the mode the controller drives in; auto = the autopilot's path:
                                 # ArduPilot MANUAL, PX4 OFFBOARD, generic GUIDED
  output: auto                   # auto = the autopilot's path (ArduPilot rc_override, PX4 actuator);
                                 # rc_override | servo | actuator forces one (experiments)
  state_source: auto             # odometry | local_position (LOCAL_POSITION_NED + ATTITUDE) | auto;
                                 # ArduPilot always local_position, PX4 always odometry
  timing: realtime               # realtime: 100 Hz monotonic tick; odometry: one tick per sample
  control_rate_hz: 100.0         # control tick rate in realtime timing
  odometry_timeout_s: 0.2        # older state -> neutral thrust + STATUSTEXT
  heartbeat_timeout_s: 5.0       # no autopilot HEARTBEAT (1 Hz) for this long -> neutral thrust;
                                 # 5 s rides out 3 lost in a row (ArduPilot's FS_GCS_TIMEOUT default)
  max_tick_dt_s: 0.05            # longest dt a single controller tick will integrate
  stream_rate_hz: 100.0          # highest state rate asked for (each autopilot caps it below)
  stream_request_period_s: 2.0   # repeat SET_MESSAGE_INTERVAL until the state streams
  status_period_s: 1.0           # STATUSTEXT/summary cadence for the console status line
  param_blend_s: 1.0             # after a parameter change, thrust blends old -> new over this time
  telemetry_rate_hz: 10.0        # controller internals as NAMED_VALUE_FLOAT; 0 = off
  ardupilot:                     # ArduPilot Rover (config/autopilots/ardupilot-rover.parm)
    sched_loop_rate_hz: 50.0     # the autopilot's SCHED_LOOP_RATE: streams are capped at 0.8 x it
    override_switch_channel: 7   # RC channel with RCn_OPTION 46 (RC Override Enable); 0 = none
    controller: aitsmc-gentle    # the controller on ArduPilot (a real boat: gentle on the thrusters,
                                 # docs/design.md "A gentle AITSMC"); "" = control.yaml's
                                 # controller.type. --controller and the CTL_TYPE parameter win
  px4:                           # PX4 (config/autopilots/px4-boat.params)
    state_rate_hz: 30.0          # ODOMETRY rate asked for (PX4's onboard-link default)
    setpoint_rate_hz: 10.0       # OFFBOARD proof-of-life setpoints (PX4 needs > 2 Hz)
    port_output: 1               # the output (PWM_MAIN_FUNCn = 301) wired to the port ESC
    stbd_output: 2               # the output (PWM_MAIN_FUNCn = 302) wired to the starboard ESC
    controller: aitsmc-gentle    # the controller on PX4; as ardupilot.controller
  effect_check:                  # while engaged: do the commands take effect?
    enabled: true
    timeout_s: 0.5               # no confirmation for this long -> stop commanding, say why
    tolerance_us: 40.0           # reported PWM within this of a recent command confirms it
    lag_s: 0.2                   # a report may confirm a command sent this long before it
    feedback_rate_hz: 10.0       # RC_CHANNELS / SERVO_OUTPUT_RAW rate asked for
  mission:
    default_speed: 0.5           # m/s for legs before any DO_CHANGE_SPEED
    max_speed: 1.0               # DO_CHANGE_SPEED above this is rejected [m/s]
    far_threshold_m: 5.0         # farther than this from the first waypoint: start at the boat
    skip_home: false             # drop item 0 of missions uploaded to the companion; item 0 of
                                 # an ArduPilot mission is home and always dropped
    mirror_vehicle: true         # download the autopilot's mission and track it
    protocol_timeout_s: 1.5      # mission protocol retry timeout for uploads to the companion (MAVLink default)
    mirror_timeout_s: 0.25       # retry timeout when downloading the autopilot's mission (local link)
    protocol_retries: 5
    origin_request_period_s: 1.0 # ask for GPS_GLOBAL_ORIGIN this often until it arrives
    after_restart: resume        # restarted mid-mission (crash, watchdog, kill -9) while the autopilot
                                 # stayed armed in the engage mode: resume from where the boat is on
                                 # the path | wait for the operator to re-enter the engage mode
    progress_period_s: 2.0       # write the mission progress to state_dir every this many s of path
    resume_max_gap_s: 60.0       # progress saved longer ago than this (or before a reboot) is not resumed
    join_ramp_s: 5.0             # a path taken on part-way (a restart resumed, an edit joined): its reference
                                 # starts at the boat's own speed along it and reaches the path's speed
                                 # in this time [s] (0: at the path's speed at once); docs/design.md
    verify_period_s: 5.0         # engaged on an autopilot mission without mission ids (ArduPilot):
                                 # read it again this often to see edits of the same length
    verify_budget_bytes_s: 1500  # ... but less often if that takes more link than this on average [B/s]
    upload_probe_period_s: 1.0   # ... and between reads ask for the item count this often (~40 B/s): an
                                 # autopilot busy with a ground station's upload refuses it, and the
                                 # mission is read as soon as the upload is over; 0 = off
  logs:                          # sized for an SD card: README "Logs and reports", docs/benchmarks.md
    dir: ""                      # folder for usv-companion.tlog and ticks.csv; "" = no logs (--log-dir)
    tlog: true                   # MAVLink .tlog: every frame sent and received (the streams below
                                 # thinned) plus a TICK record of every engaged control tick
    csv: false                   # ticks.csv: the same TICK records as CSV (about 430 B a tick)
    streams:                     # periodic telemetry thinned in the tlog, per message and sender:
      - ODOMETRY                 # the state streams of ArduPilot (SRx_*) and PX4 (onboard mode)
      - ATTITUDE
      - ATTITUDE_QUATERNION
      - LOCAL_POSITION_NED
      - GLOBAL_POSITION_INT
      - GPS_RAW_INT
      - VFR_HUD
      - SYS_STATUS
      - EXTENDED_SYS_STATE
      - HIGHRES_IMU
      - RAW_IMU
      - SCALED_IMU
      - SCALED_PRESSURE
      - AHRS
      - AHRS2
      - VIBRATION
      - NAV_CONTROLLER_OUTPUT
      - ATTITUDE_TARGET
      - POSITION_TARGET_LOCAL_NED
      - ESTIMATOR_STATUS
      - SYSTEM_TIME
      - SERVO_OUTPUT_RAW
      - RC_CHANNELS
      - RC_CHANNELS_OVERRIDE       # ours, like the next one (PX4 OFFBOARD proof of life)
      - SET_POSITION_TARGET_LOCAL_NED
    stream_rate_hz: 10.0         # at most this many of each stream per second while engaged
    idle_stream_rate_hz: 1.0     # ... and while not engaged (the tlog is written all the time)
    max_bytes: 32000000          # rotate a log file when it would exceed this size
    backups: 7                   # rotated files kept (.1 newest ... .7 oldest): at most 8 x 32 MB
                                 # = 256 MB per log file
  signing:                       # MAVLink 2 message signing (docs/security.md)
    key_file: ""                 # "" = off; relative to this file; a MAVProxy passphrase (SHA-256), 64 hex characters or 32 raw bytes (docs/security.md)
    link_id: 1                   # our signing link id
    accept_unsigned:             # read-only telemetry read unsigned, from the autopilot only; never commands
      - HEARTBEAT
      - ODOMETRY
      - ATTITUDE
      - LOCAL_POSITION_NED
      - GLOBAL_POSITION_INT
      - GPS_GLOBAL_ORIGIN
      - SYS_STATUS
      - SERVO_OUTPUT_RAW
      - RC_CHANNELS                # ArduPilot's echo of the overrides (the effect check)
      - MISSION_CURRENT
      - STATUSTEXT
  state_dir: ""                  # folder for persisted parameters and missions; "" = none (--state-dir)
  files:
    vehicle: vehicle.yaml        # nominal model for the controller
    control: control.yaml        # controller gains, guidance, reference filter
    thrusters: thrusters.yaml    # PWM table and channels
