# Environmental disturbance presets (SPEC section 4, paper eqs 9-20).
# Directions (beta_*) are where the current, waves and wind travel TOWARDS, NED [rad].
# Every noise signal is zero-mean Gaussian, drawn at noise_rate_hz and held in between.
presets:
  paper-5.1:
    noise_rate_hz: 20.0
    current:
      enabled: true
      mu_c: 0.5            # Gauss-Markov time constant inverse [1/s] (eq 9)
      sigma_w_c: 1.0       # std of w_c
      beta_c: 0.77         # [rad]
      scale: 1.0           # multiplies nu_c (the paper's 5.2 halves it)
      V_c0: 0.0            # initial current speed [m/s]
    waves:
      enabled: true
      K_w: 0.64            # eq 11, 13
      lambda_w: 0.1        # damping ratio
      omega_0: 0.8         # peak frequency [rad/s]
      sigma_w_F1: 10.0
      sigma_w_F2: 2.0
      sigma_w_N1: 1.0
      sigma_w_N2: 0.1
      beta_wave: 0.77      # [rad]
      d_F_max: 15.0        # clamp of the drift random walk [N]
      d_N_max: 3.0         # clamp of the drift random walk [N m]
      gravity: 9.81
    wind:
      enabled: true
      V_w: 10.28           # [m/s]
      beta_wind: 0.77      # [rad]
      rho_a: 1.2           # air density [kg/m^3]
      CD_lAF_head: 0.55    # CD_lAF for |gamma_rw| <= pi/2
      CD_lAF_tail: 0.6     # CD_lAF otherwise
      CD_t: 0.9
      delta: 0.6
      C_N_slope: 0.18      # C_N = -C_N_slope (gamma - pi/2) C_Y (eq 20)
  paper-5.2:
    base: paper-5.1
    current: {scale: 0.5}
    wind: {V_w: 5.11}
  calm:
    base: paper-5.1
    current: {enabled: false}
    waves: {enabled: false}
    wind: {enabled: false}
  rough:                   # a stress test beyond the paper: its 5.1 sea, waves and wind scaled up
    base: paper-5.1        # current as in 5.1 (the full current, not 5.2's half)
    waves:                 # x1.5 wave-force noise and drift bounds
      sigma_w_F1: 15.0
      sigma_w_F2: 3.0
      sigma_w_N1: 1.5
      sigma_w_N2: 0.15
      d_F_max: 22.5
      d_N_max: 4.5
    wind: {V_w: 12.0}      # [m/s] Beaufort 6 (5.1: 10.28); wind loads x1.36
