# Controller, guidance and reference-filter settings (SPEC sections 5-6).
# Shared by the onboard service, the headless scenarios and the campaigns.
controller:
  type: aitsmc            # aitsmc (the paper's) or asmc (baseline, SPEC 5.2)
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
guidance:                 # eqs 44-48
  k_U: 0.1                # along-track gain
  Delta_L: 1.0            # look-ahead distance [m]
  u_max: 1.0              # desired-speed limit [m/s] (eq 48)
  still_speed: 0.05       # below this |nu| the sideslip beta is taken as 0 [m/s]
reference_filter:         # differentiator for psidot_d, psiddot_d, udot_d under guidance
  omega_n: 1.0            # natural frequency [rad/s]; kept below the sideslip-coupling loop (docs/design.md)
  zeta: 1.0               # damping ratio
