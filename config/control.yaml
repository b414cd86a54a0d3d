# Controller, guidance and reference-filter settings (SPEC sections 5-6).
# Shared by the onboard service, the headless scenarios and the campaigns.
controller:
  type: aitsmc            # aitsmc (the paper's), aitsmc-smooth, aitsmc-gentle, asmc (SPEC 5.2) or pid
  aitsmc:
    surge:                # eqs 29-35
      alpha: 1.0          # alpha_u > 0
      q: 3                # q_u, odd, 0 < q < p
      p: 5                # p_u, odd
      k_theta: 2.0        # adaptation rate of K1 [1/s]
      mu: 0.01            # sliding-loss threshold on |s|
      K_min: 0.1          # lower gain bound (eq 34)
      K_max: 10.0         # upper gain bound (SPEC 5.1; not in the paper)
      K2: 0.1             # linear gain (eq 33)
    heading:              # eqs 39-43
      alpha: 1.0
      beta: 3.0
      q: 3
      p: 5
      k_theta: 2.0
      mu: 0.01
      K_min: 0.1
      K_max: 10.0
      K2: 0.1
  asmc:                   # same k_theta, mu, K_min, K_max, K2 as aitsmc (like for like)
    lambda_u: 0.001
    lambda_psi: 1.0
  pid:                    # classical baseline (usv_companion/control/pid.py, docs/campaigns.md)
    # Pole placement on the nominal model, tuned once on seed 0 of both scenarios
    # (python -m sim_bridge.campaign.tune_pid): omega_u = 4, omega_psi = 4 rad/s, the
    # best admissible grid point (bandwidth <= 4 rad/s, chattering <= AITSMC's).
    kp_u: 129.0           # surge P [N/(m/s)]       = m11 omega_u            (m11 = 32.25 kg)
    ki_u: 129.0           # surge I [N/m]           = m11 omega_u^2 / 4      (critically damped)
    kp_psi: 110.24        # heading P [N m/rad]     = m33 omega_psi^2        (m33 = 6.89 kg m^2)
    ki_psi: 44.096        # heading I [N m/(rad s)] = kp_psi omega_psi / 10  (Fossen)
    kd_psi: 55.12         # yaw-rate gain [N m s/rad] = 2 zeta omega_psi m33 (zeta = 1)
    t_aw: 0.5             # back-calculation anti-windup time constant [s]
    ff_u: true            # feed-forward of the nominal surge model at u_d (drag, udot_d)
    ff_psi: true          # feed-forward of the nominal yaw model at r_d (f_psi, rdot_d)
  aitsmc_smooth:          # aitsmc-smooth (usv_companion/control/smooth.py, docs/design.md)
    # Tuned with python -m sim_bridge.campaign.tune_smooth on seeds 100001..100200 (field
    # and ideal); the evaluation in docs/campaigns.md uses seeds from 1.
    surge:                # the AITSMC surface (eqs 29-30) with smooth laws
      alpha: 1.75         # alpha_u > 0 (the paper: 1)
      q: 3                # q_u, odd, 0 < q < p
      p: 5                # p_u, odd
      k_theta: 2.0        # adaptation rate of K1 [1/s]
      mu: 0.05            # gain law's dead zone: K1 decays while |s| < mu, grows above [m/s]
      K_min: 0.1          # lower gain bound
      K_max: 10.0         # upper gain bound
      K2: 0.1             # linear gain (eq 33)
      phi: 0.05           # boundary layer of |s|^(1/2) sign(s) [m/s]
      eps: 0.02           # boundary layer of |e|^(q/p) sign(e) [m/s]
      sigma_0: 0.0        # surface noise [m/s] below which phi and mu do not widen
    heading:              # the AITSMC surface (eqs 39-40) with smooth laws
      alpha: 1.0
      beta: 3.5           # beta_psi (the paper: 3)
      q: 3
      p: 5
      k_theta: 2.0
      mu: 0.05            # [rad/s]
      K_min: 0.1
      K_max: 10.0
      K2: 0.1
      phi: 0.05           # [rad/s]
      eps: 0.02           # [rad]
      sigma_0: 0.0        # [rad/s]
    T_beta: 3.0           # longest time constant of the sideslip beta's low-pass (eq 47) [s] (0: off)
    beta_noise: 0.09      # beta increment per tick [rad] at which that low-pass is half on
    T_e: 0.0              # low-pass time constant of the tracking errors [s] (0: off)
    T_f: 0.03             # low-pass time constant of the commanded forces [s] (0: off)
    noise_gain: 3.0       # phi and mu widen to sqrt(phi^2 + (c sigma_s)^2): c [-], 0 = fixed
    T_noise: 1.0          # averaging time of the surface noise sigma_s [s]
    noise_diff: 1         # sigma_s from the surface's tick-to-tick difference (1) or its
                          # second difference (2: blind to the surface's own smooth motion)
  aitsmc_gentle:          # aitsmc-gentle (usv_companion/control/smooth.py, docs/design.md
    # "A gentle AITSMC"): the default on ArduPilot and PX4 (config/companion.yaml
    # ardupilot.controller, px4.controller). aitsmc-smooth's structure; tuned with
    # python -m sim_bridge.campaign.tune_gentle on seeds 0-99 (field and three
    # ArduPilot-like estimates, ideal); the evaluation uses seeds from 1000.
    surge:
      alpha: 1.75
      q: 3
      p: 5
      k_theta: 2.0
      mu: 0.05            # [m/s]
      K_min: 0.1
      K_max: 10.0
      K2: 0.1
      phi: 0.05           # [m/s]
      eps: 0.02           # [m/s]
      sigma_0: 0.0        # [m/s]
    heading:
      alpha: 1.0
      beta: 3.0           # the paper's (aitsmc-smooth: 3.5)
      q: 3
      p: 5
      k_theta: 2.0
      mu: 0.01            # [rad/s] (aitsmc-smooth: 0.05): narrow while the surface is quiet
      K_min: 0.1
      K_max: 10.0
      K2: 1.0             # linear gain (aitsmc-smooth: 0.1): smooth authority, no chattering
      phi: 0.01           # [rad/s] (aitsmc-smooth: 0.05)
      eps: 0.02           # [rad]
      sigma_0: 0.002      # [rad/s]: about 2x the surface's own second-difference motion
                          # under the paper's sea with the true state (0.001 rad/s, seed
                          # 1000); the field estimate's noise is 15-25x that (tune_gentle)
    T_beta: 3.0
    beta_noise: 0.09
    T_e: 0.0
    T_f: 0.03
    noise_gain: 100.0     # layers widen to sqrt(phi^2 + c^2 max(sigma_s^2 - sigma_0^2, 0))
                          # (aitsmc-smooth: 3): a noisy or late estimate makes the heading
                          # law nearly linear, the true state leaves it sharp.
                          # python -m sim_bridge.campaign.tune_gentle (seeds 0-99): the
                          # gentlest point of c = 40..100 with both ideal advantages kept
                          # and <= 0.095 m on field (docs/design.md, "A gentle AITSMC")
    T_noise: 1.0
    noise_diff: 2         # (aitsmc-smooth: 1) the second difference: noise and a late
                          # estimate's held samples widen the layers, the surface's own
                          # motion under the paper's sea does not (with 1 it did, and the
                          # heading lost its 5.1 advantage over ASMC)
    thrust_rate: 0.0      # largest change of a thruster's commanded thrust [N/s] (0: none)
    # Eq (46)'s along-track loop, its own (usv_companion/guidance/tracking.py,
    # AlongTrackIntegral): an integral removes the steady lead b / k_U that a speed
    # estimate reading b low leaves (ArduPilot's EKF3 measured: b = 0.018 m/s RTK-like,
    # 0.023 m/s standard GNSS: the boat ran 0.14 m ahead of its reference), and a stiffer
    # k_U than the paper's 0.1 (a 10 s position loop) holds the along-track wander that
    # the estimate's surge errors integrate into. k_I_x from the loop, not a search:
    # x_e'' + k_U x_e' + k_I_x x_e = 0 at damping 0.7 gives k_I_x = (k_U / 1.4)^2.
    k_U: 0.2              # [1/s] along-track gain (guidance.k_U: the paper's, other controllers)
    k_I_x: 0.02           # [1/s^2] (0: eq 46 as printed); (0.2 / 1.4)^2, time constant 10 s
    dU_I_max: 0.05        # [m/s]: about twice the largest speed bias measured
    I_window_m: 0.5       # [m]: integrates only near the reference (not while joining)
guidance:                 # eqs 44-48
  k_U: 0.1                # along-track gain
  Delta_L: 1.0            # look-ahead distance [m]
  u_max: 1.0              # desired-speed limit [m/s] (eq 48)
  # Sideslip beta of eq (47) (docs/design.md, "Choices where the paper is silent"):
  # beta = atan(v / max(u, u_beta_min)). The floor sits just below the paper
  # 5.2 path's slowest speed (0.416 m/s), so along that path beta is the paper's
  # atan2(v, u); it bounds the sideslip loop's gain (about 1/u) where u is low or negative.
  u_beta_min: 0.4         # surge floor in the sideslip [m/s]
reference_filter:         # differentiator for psidot_d, psiddot_d, udot_d under guidance
  omega_n: 1.0            # natural frequency [rad/s]; kept below the sideslip-coupling loop (docs/design.md)
  zeta: 1.0               # damping ratio
