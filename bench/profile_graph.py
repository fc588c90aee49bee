"""Where a lockstep sample's time goes: ``python bench/profile_graph.py``.

Runs the constant-forging experiment through the whole graph (as bench_graph does) under
cProfile and prints the cost per call of rclpy's publish and of the executor's take-and-
dispatch, the calls per sample, and the top functions.  cProfile itself slows Python code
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
    for (filename, _line, name), (cc, _nc, tottime, cumtime, _callers) in stats.stats.items():
        if name in ("publish", "spin_once") and "rclpy" in filename or name in ("<built-in method rclpy._rclpy_pybind11.publish>",
                                                                                 "<built-in method rclpy._rclpy_pybind11.spin_once>"):
            print(f"{name:>10} ({filename.split('/')[-1]}): {cc / samples:.1f} calls per sample, "
                  f"{tottime / cc * 1e6:.1f} us own time per call")
    stats.sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
