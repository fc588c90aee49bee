"""Where a lockstep sample's time goes: ``python bench/profile_graph.py``.

Runs the constant-forging experiment through the whole graph (as bench_graph does) under
cProfile and prints the cost per call of rclpy's publish, the executor's own time per sample
(take, dispatch, its C++ loop), and the top functions.  cProfile itself slows Python code
down, so the absolute times are upper bounds; the split is what it is for.
"""
from __future__ import annotations

import cProfile
import pstats
from dataclasses import replace


def main(sim_s: float = 20.0) -> None:
    from hammer_control.cell.experiments import ControllerSetup, experiment
    from hammer_control.cell.runner import run_experiment
    from hammer_control.fuzzy import default_surface

    default_surface()  # compiled once per process; not part of a sample
    exp = replace(experiment("constant"), duration_s=sim_s)
    profile = cProfile.Profile()
    profile.enable()
    log = run_experiment(exp, ControllerSetup("fuzzy_pid", "fuzzy_pid"))
    profile.disable()
    samples = len(log.time_s)
    stats = pstats.Stats(profile)
    print(f"{samples} samples, {log.loop_wall_s:.2f} s wall under the profiler "
          f"({log.loop_wall_s / samples * 1e6:.0f} us per sample)")
    for (filename, _line, name), (cc, _nc, tottime, _cumtime, _callers) in stats.stats.items():
        if (name == "publish" and "rclpy" in filename) or "_rclpy_pybind11.publish" in name:
            print(f"{name:>10} ({filename.split('/')[-1]}): {cc / samples:.1f} calls per sample, "
                  f"{tottime / cc * 1e6:.1f} us own time per call")
        if "_rclpy_pybind11" in name and "spin" in name:  # the executor's own loop, C++
            print(f"executor ({name}): {tottime / samples * 1e6:.1f} us own time per sample")
    stats.sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
