# Headless reproductions of the paper's experiments (SPEC section 7).
scenarios:
  speed-heading:           # paper 5.1
    duration_s: 40.0
    dt: 0.01               # control period = plant step [s] (100 Hz)
    disturbances: paper-5.1
    eta0: [0.0, 0.0, 0.0]  # x, y, psi
    nu0: [0.0, 0.0, 0.0]   # u, v, r
    speed_heading:
      u_d: 0.7             # [m/s]
      psi_amplitude: 0.4   # psi_d = A sin(omega t) + offset [rad]
      psi_omega_over_pi: 0.1
      psi_offset: 0.4
  trajectory:              # paper 5.2
    duration_s: 200.0
    dt: 0.01
    disturbances: paper-5.2
    eta0: [0.0, 0.0, 0.0]
    nu0: [0.0, 0.0, 0.0]
    trajectory:            # x_d = A_x sin(w_x t), y_d = -A_y cos(w_y t) + c_y
      A_x: 10.0
      w_x_over_pi: 0.02
      A_y: 20.0
      w_y_over_pi: 0.01
      c_y: 21.5
