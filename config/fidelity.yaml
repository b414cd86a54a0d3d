# Simulation fidelity presets: how far the simulated boat is from the paper's ideal one
# (`usv-sim scenario|campaign|serve --fidelity NAME`; docs/design.md "Field fidelity").
# `ideal` is the paper's setting: the controller gets the true state at every 100 Hz tick
# and the thrusters deliver the commanded thrust at once. The `field` presets add what a
# real VTec-S-III-class boat with T200-class thrusters and an ArduPilot or PX4 autopilot
# has. Sources are cited per value; where no published number exists the comment says so
# and says what the value rests on. Times in seconds, angles in radians.
#
# thrusters (sim_bridge/actuators.py), per thruster, every control tick:
#   commanded thrust -> PWM of config/thrusters.yaml rounded to whole microseconds
#   -> ESC dead band around neutral -> steady thrust from the same table
#   -> first-order spin-up (time constant) -> slew limit -> the plant.
# sensing (sim_bridge/sensing.py): the autopilot samples its estimate at `rate_hz` (on
#   the ticks of its `loop_rate_hz` main loop when > 0), each channel the true value
#   `lag_s` earlier plus `bias` plus the estimate's error (first-order Gauss-Markov per
#   channel: standard deviation `sigma`, correlation time `correlation_s`, 0 = white),
#   and the companion receives it `latency_s` later; between samples the companion holds
#   its last command, as the onboard service does. Every error is drawn from the run's
#   own seeded PCG64 stream.
presets:
  ideal:
    thrusters: {enabled: false}
    sensing: {enabled: false}

  field:                         # RTK-like GNSS + EKF3, ArduPilot Rover streaming at 40 Hz
    thrusters:
      enabled: true
      quantise_pwm: true         # whole-microsecond PWM: RC_CHANNELS_OVERRIDE and
                                 # DO_SET_SERVO carry integer microseconds (MAVLink common.xml)
      esc_deadband_us: 25.0      # 1500 +- 25 us gives no rotation: the Blue Robotics Basic
                                 # ESC's dead band as commonly quoted (not confirmed against
                                 # the maker's page here) and the flat band (1475-1525 us) of
                                 # the shipped T200 table; matters for a measured table with
                                 # points inside the band
      time_constant_s: 0.1       # spin-up; ~110 ms (+-10 ms) from command to output change
                                 # measured on a T200 + Basic ESC at a 100 Hz PWM input
                                 # (Blue Robotics forum, "Response time and minimum rotation
                                 # speed for T200 with Basic ESC", thread 11112). No published
                                 # first-order identification of the T200 was found; replace
                                 # with a step test of your own thrusters
      slew_rate_N_per_s: 200.0   # largest thrust change per second: a full reversal
                                 # (-30 -> 36.5 N) in 0.33 s, about three time constants, so
                                 # it binds only on large steps. No maker figure exists (the
                                 # ESC firmware limits motor acceleration); 0 = no limit
    sensing:                     # MEASURED on the real ArduPilot Rover firmware (4.7.0-dev
                                 # SITL, ../shared/ardupilot) flying the 5.2 mission in AUTO
                                 # on `usv-sim physics` (paper-5.2 sea), shipped
                                 # ardupilot-rover.parm, its simulated u-blox GPS as it boots
                                 # (no position noise: the RTK-like case), EKF3: the estimate
                                 # as the companion pairs it (LOCAL_POSITION_NED + ATTITUDE)
                                 # against the truth log, seeds 1000-1002, 150 s each,
                                 # medians (spread across seeds in docs/design.md "The
                                 # estimate of the real firmware"). Command:
                                 #   python bench/measure_estimate.py --seeds 3 --speedup 5
      enabled: true
      rate_hz: 40.0              # measured 40.00 Hz: SRn rate asked at 50 Hz is capped at
                                 # 0.8 x SCHED_LOOP_RATE (50) = 40 Hz; every position has its
                                 # attitude of the same time_boot_ms (measured: 100 %)
      loop_rate_hz: 50.0         # measured: intervals 20-20-20-40 ms (median 20, jitter
                                 # 8.7 ms, max 40): 4 sends on 5 ticks of the 50 Hz loop
      latency_s: 0.045           # measured: the thrust reaches the physics 45 ms after the
                                 # sample it answers (bench/firmware_tracking.py, thrust_lag_ms,
                                 # every run; 25 ms at SCHED_LOOP_RATE 200): the stream leaves
                                 # on a loop tick, the RC override sent in reply reaches the
                                 # outputs on a later one (was 0.02, one 50 Hz period, a guess);
                                 # on the 100 Hz tick grid: 4 ticks
      onset_s: 11.0              # measured: for the first 10-12 s after the companion
                                 # engages, EKF3's velocity runs 0.20-0.25 s behind the truth
                                 # (surge), then within 0.02 s (bench/firmware_tracking.py,
                                 # "onset", seeds 1000, 1010, 1013: docs/design.md "The
                                 # estimate's start-up"); the *onset_lag_s values hold until
                                 # then. Not seen in the AUTO runs above: AUTO accelerates
                                 # gently, the companion at full thrust
      position:                  # north and east, each [m]
        sigma: 0.016             # measured rms per axis 0.013-0.018 m (of it a bias over a
                                 # run of -0.012..-0.015 m north, +0.008 m east: the EKF's
                                 # along-track position behind the boat), taken as noise
        correlation_s: 7.0       # measured 1/e time of the error 5.2-11.3 s
        lag_s: 0.015             # measured best time shift 0.005-0.0225 s
        onset_lag_s: 0.045       # measured over the onset: median 0.040 (north), 0.055 (east)
      heading:
        sigma: 0.0018            # measured spread 0.0016-0.0019 rad
        correlation_s: 12.0      # measured 2.2-13.8 s
        bias: 0.0165             # measured +0.0164..+0.0165 rad (0.95 deg) on every seed:
                                 # the EKF's yaw against the physics' heading
      velocity:                  # body u [m/s] (and v where `sway` is not given)
        sigma: 0.006             # measured spread 0.005-0.007 m/s about the bias (rms 0.019)
        correlation_s: 5.0       # measured 3.4-6.6 s
        onset_lag_s: 0.23        # measured over the onset: 0.20-0.25 s in every 2 s window
        bias: -0.018             # measured -0.018 m/s on every seed: the speed reads 3.6 %
                                 # low at 0.5 m/s (the boat runs b / k_U ahead of its
                                 # reference under eq 46 without an along-track integral)
      sway:                      # body v [m/s]
        sigma: 0.010             # measured spread 0.009-0.011 m/s about the bias (rms 0.013)
        correlation_s: 2.0       # measured 1.5-2.2 s
        bias: 0.009              # measured +0.009 m/s on every seed
        onset_lag_s: 0.15        # measured over the onset: median 0.15 s (windows -0.05-0.48)
      yaw_rate:
        sigma: 0.005             # measured 0.0047-0.0051 rad/s about the lagged truth
        correlation_s: 0.04      # measured 0.04 s (one to two samples)
        lag_s: 0.0575            # measured 0.0575 s on every seed: ATTITUDE.yawspeed is the
                                 # gyro through INS_GYRO_FILTER (4 Hz in ArduPilot's SITL
                                 # defaults); 0.032 rad/s rms against the truth at its stamp

  field-gnss:                    # standard (single-band, uncorrected) GNSS + compass + EKF3
    base: field                  # rate, loop grid, lags and yaw rate: as measured for field
    sensing:
      position:
        sigma: 2.1               # u-blox NEO-M8N: 2.5 m CEP horizontal (datasheet); 2.5 / 1.18.
                                 # NOT measurable on the firmware here: its simulated GPS has
                                 # no horizontal position error (SIM_GPS1_NOISE moves only the
                                 # altitude in this build: measured, 3 m gave 0.02 m rms). With
                                 # SIM_GPS1_ACC 2.5 and SIM_GPS1_VERR 0.1 m/s the EKF3 estimate
                                 # measured 0.034-0.062 m rms per axis (bench/measure_estimate.py
                                 # --gnss standard, seeds 1000-1002): the EKF's own share only
        correlation_s: 60.0      # GNSS position errors (multipath, atmosphere) drift slowly:
                                 # EKF output errors are correlated over tens of seconds to
                                 # minutes; 60 s is a modelling choice, not a datasheet value
      heading:
        sigma: 0.035             # 2 deg: magnetometer heading after calibration near a hull
                                 # with motors (ArduPilot compass calibration guidance); a
                                 # modelling choice within the commonly quoted 1-3 deg (the
                                 # simulated compass is ideal: measured 0.0017 rad spread on
                                 # the field bias of 0.0165 rad, kept from field)
        correlation_s: 10.0      # slowly varying (motor current interference); a choice
      velocity:                  # with SIM_GPS1_VERR 0.1 m/s, SIM_GPS1_ACC 2.5 (same command):
        sigma: 0.014             # measured rms 0.026-0.028 m/s per axis: about the u bias,
                                 # sqrt(0.027^2 - 0.023^2)
        correlation_s: 2.0       # measured 1.2-4.0 s
        bias: -0.023             # measured u bias
      sway:
        sigma: 0.023             # about the v bias, sqrt(0.027^2 - 0.014^2)
        correlation_s: 2.0       # measured 1.2-4.0 s
        bias: 0.014              # measured v bias

  field-px4:                     # as field, with PX4 streaming ODOMETRY at 30 Hz
    base: field
    sensing:
      rate_hz: 30.0              # PX4 Onboard link mode (MAV_1_MODE = 2): ODOMETRY 30 Hz by
                                 # default (mavlink_main.cpp stream table), AUTOPILOTS.md
      latency_s: 0.0             # PX4 sends from its own mavlink thread as the estimate
                                 # updates; transport well under one control tick
      loop_rate_hz: 0.0          # no main-loop grid (PX4's mavlink thread); the errors and
                                 # lags are ArduPilot's as measured (no PX4 firmware here)
