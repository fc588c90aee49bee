# A draw-out job as a pass schedule (program pass_schedule): the bar and its target; the
# planner draws it out with the manipulator (docs/PLANNER.md, "Drawing out").
kind: hammer_pass_schedule
version: 1
draw_out: {bar_height_m: 0.12, bar_width_m: 0.12, bar_length_m: 0.25,
           bar_target_height_m: 0.10, bar_target_width_m: 0.10, bar_tolerance_m: 0.001}
