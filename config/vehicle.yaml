# VTec S-III twin-thruster USV (Gonzalez-Garcia & Castaneda 2021), SI units.
# SPEC section 2. Both the simulator's truth model and the controllers' nominal
# model (eqs 27, 28, 37, 38) read this file; campaigns perturb the plant's copy.
vehicle:
  name: vtec-s3
  m: 30.0            # mass [kg]
  I_z: 4.1           # yaw moment of inertia [kg m^2]
  x_G: 0.0           # centre of gravity, body x [m] (eqs 3-4 assume 0)
  y_G: 0.0           # centre of gravity, body y [m]
  B: 0.41            # thruster separation [m] (eq 6)
  # Added mass (eq 3)
  X_udot: -2.25
  Y_vdot: -23.13
  Y_rdot: -1.31
  N_vdot: -16.41
  N_rdot: -2.79
  # Nonlinear sway/yaw damping (eq 5)
  Y_vv: -99.99       # Y_v|v|
  Y_vr: -5.49        # Y_v|r|
  Y_rv: -5.49        # Y_r|v|
  Y_rr: -8.8         # Y_r|r|
  N_vv: -5.49        # N_v|v|
  N_vr: -8.8         # N_v|r|
  N_rv: -8.8         # N_r|v|
  N_rr: -3.49        # N_r|r|
  # Surge damping, scheduled on |u_r| (SPEC 2)
  surge_damping:
    switch_speed: 1.2      # [m/s]
    X_u_low: -25.0         # X_u for |u_r| <= switch_speed
    X_uu_low: 0.0          # X_u|u| for |u_r| <= switch_speed
    X_u_high: 64.55        # X_u above
    X_uu_high: -70.92      # X_u|u| above
  # Hull geometry for the speed-dependent linear sway/yaw damping (SPEC 2)
  hull:
    L: 1.01          # waterline length [m]
    T: 0.09          # draft [m]
    b: 0.27          # beam [m]
    rho_w: 1000.0    # water density [kg/m^3]
  # Wind geometry (eq 17)
  wind_geometry:
    A_FW: 0.225      # projected frontal area [m^2]
    A_LW: 0.3        # projected lateral area [m^2]
    L_OA: 1.01       # length overall [m] (paper gives none: waterline length)
  thrust_min: -30.0  # per thruster [N]
  thrust_max: 36.5   # per thruster [N]
