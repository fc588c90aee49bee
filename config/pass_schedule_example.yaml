# Pass schedule for the blow-energy planner (hammer_control.planner.pass_schedule).
# A 180 mm billet forged in three passes; each pass strikes until the workpiece is at its
# target height within the tolerance, never harder than max_energy_j.  Run it with
#   ros2 run hammer_control planner --ros-args -p program:=pass_schedule \
#     -p pass_schedule_file:=config/pass_schedule_example.yaml
kind: hammer_pass_schedule
version: 1
workpiece_height_m: 0.180
passes:
  - target_height_m: 0.170
    max_energy_j: 28000.0
    tolerance_m: 0.001
  - target_height_m: 0.160
    max_energy_j: 20000.0
    tolerance_m: 0.001
  - target_height_m: 0.150
    min_energy_j: 1000.0
    max_energy_j: 12000.0
    tolerance_m: 0.001
