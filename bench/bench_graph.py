"""The whole graph in lockstep, as a multiple of real time (through the real topics).

plant_sim, sensor_driver, controller (fuzzy-PID) and planner in one process on one
EventsExecutor, tracking the constant-forging reference; timed from the reference to the end
of the run (bring-up excluded).  Measured with and without the recorder in the graph.  The
figure varies by up to a third from run to run on this machine, so each is the best of
REPEATS runs, with the median beside it.
"""
from __future__ import annotations

import tempfile
from dataclasses import replace
from pathlib import Path

SIM_S = 20.0
REPEATS = 5


def _factor(record: bool) -> float:
    from hammer_control.cell.experiments import ControllerSetup, experiment
    from hammer_control.cell.runner import run_experiment

    exp = replace(experiment("constant"), duration_s=SIM_S)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag" if record else None
        log = run_experiment(exp, ControllerSetup("fuzzy_pid", "fuzzy_pid"), bag_path=bag)
    return log.realtime_factor


def bench_graph() -> dict:
    import statistics

    plain = [_factor(record=False) for _ in range(REPEATS)]
    recorded = [_factor(record=True) for _ in range(REPEATS)]
    return {
        "graph_lockstep_realtime_factor": max(plain),
        "graph_lockstep_realtime_factor_median": statistics.median(plain),
        "graph_lockstep_with_recorder_realtime_factor": max(recorded),
        "graph_lockstep_with_recorder_realtime_factor_median": statistics.median(recorded),
        "graph_lockstep_sim_s": SIM_S,
        "graph_lockstep_repeats": REPEATS,
    }


if __name__ == "__main__":
    print(bench_graph())
