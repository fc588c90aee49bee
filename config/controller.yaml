# Controller settings as a ROS parameters file (the defaults of docs/CONTROL.md written
# out). Start with:
#   ros2 run hammer_control controller --ros-args --params-file config/controller.yaml
# and change any of them live, e.g. ros2 param set /controller mode pid
controller:
  ros__parameters:
    mode: fuzzy_pid            # tc | pid | fuzzy_pid
    state_timeout_s: 0.02      # watchdog: 5 samples at 250 Hz
    kp: 100.0                  # paper's initial gains; u in mm of servo per m of error
    ki: 200.0
    kd: -5.0
    pid_output_unit_m: 0.001
    derivative_tau_s: 0.02
    quant_e_per_m: 200.0       # e = +-15 mm spans the fuzzy universe
    quant_ec_s_per_m: 40.0     # ec = +-0.075 m/s spans the fuzzy universe
    scale_kp: 25.0
    scale_ki: 200.0
    scale_kd: 3.0
    servo_setpoint_limit_m: 0.0075
    overlap_compensation_m: 0.0015
    servo_kp_ma_per_m: 2000.0
