"""Where a lockstep sample's time goes: ``python bench/profile_graph.py [--composed]``.

Runs the constant-forging experiment through the whole graph (as bench_graph does) under
cProfile and prints, per sample, the cost of each node's callbacks (inclusive), of the plant
model's step, of rclpy's publish, and the executor's own time (take, dispatch, its C++
loop), then the top functions.  cProfile itself slows Python code down, so the absolute
times are upper bounds; the split is what it is for.  ``--composed``: the control stack's
layout (driver and controller composed), else the separate one `make run` uses.
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
from dataclasses import replace

# (label, file suffix, function) of the per-sample callbacks and costs worth a line each.
SPLIT = (
    ("plant_sim: command -> step -> publish", "plant_node.py", "_on_command"),
    ("  plant model step", "model.py", "step"),
    ("sensor_driver: A/D frame", "driver_node.py", "_on_adc"),
    ("controller: state (composed: inside the driver's)", "controller_node.py", "take_state"),
    ("planner: state", "planner_node.py", "_on_state"),
    ("planner: controller status", "planner_node.py", "_on_controller_status"),
    ("cell operator: status", "runner.py", "_on_status"),
    ("cell operator: truth", "runner.py", "_on_truth"),
    ("rclpy publish (all)", "publisher.py", "publish"),
)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="profile_graph", description=__doc__.splitlines()[0])
    parser.add_argument("--composed", action="store_true", help="the control stack's layout")
    parser.add_argument("--sim-s", type=float, default=20.0, help="simulated seconds (default 20)")
    args = parser.parse_args(argv)
    from hammer_control.cell.experiments import ControllerSetup, experiment
    from hammer_control.cell.runner import run_experiment
    from hammer_control.fuzzy import default_surface

    default_surface()  # compiled once per process; not part of a sample
    exp = replace(experiment("constant"), duration_s=args.sim_s)
    profile = cProfile.Profile()
    profile.enable()
    log = run_experiment(exp, ControllerSetup("fuzzy_pid", "fuzzy_pid"), composed=args.composed)
    profile.disable()
    samples = len(log.time_s)
    stats = pstats.Stats(profile)
    per_sample_us = log.loop_wall_s / samples * 1e6
    print(f"{'composed' if args.composed else 'separate'} layout: {samples} samples, "
          f"{log.loop_wall_s:.2f} s wall under the profiler ({per_sample_us:.0f} us per sample)")
    for label, suffix, function in SPLIT:
        cum = sum(v[3] for (f, _l, n), v in stats.stats.items() if n == function and f.endswith(suffix))
        print(f"  {label:<52} {cum / samples * 1e6:7.1f} us/sample ({100 * cum / log.loop_wall_s:4.1f} %)")
    for (_f, _l, name), (_cc, _nc, tottime, _cum, _callers) in stats.stats.items():
        if "_rclpy_pybind11" in name and "spin_until_future_complete" in name:  # the executor, C++
            print(f"  {'executor own time (take, dispatch, loop)':<52} {tottime / samples * 1e6:7.1f} "
                  f"us/sample ({100 * tottime / log.loop_wall_s:4.1f} %)")
    stats.sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
