# Thrusters: thrust <-> PWM table and output channels (SPEC section 9).
# The simulator applies the same table in reverse. Replace the table with measured
# data for a real boat (monotone, thrust in N, PWM in microseconds).
thrusters:
  neutral_pwm: 1500            # us; also the value sent when thrust must be zero
  table:                       # default: a T200-class bidirectional ESC curve
    pwm:    [1100, 1200, 1300, 1400, 1475, 1525, 1600, 1700, 1800, 1900]
    thrust: [-30.0, -21.5, -12.7, -4.6, 0.0, 0.0, 4.8, 14.5, 25.5, 36.5]
  actuator_pwm_min: 1100       # PWM that DO_SET_ACTUATOR value -1 stands for
  actuator_pwm_max: 1900       # PWM that DO_SET_ACTUATOR value +1 stands for
  port:
    rc_channel: 1              # RC_CHANNELS_OVERRIDE channel (1-based)
    servo: 1                   # MAV_CMD_DO_SET_SERVO servo number
    actuator: 1                # MAV_CMD_DO_SET_ACTUATOR index 1..6 (param1..param6)
  stbd:
    rc_channel: 3
    servo: 3
    actuator: 2
