"""The whole graph in lockstep, as a multiple of real time (through the real topics), beside
the plant model alone in the same run.

plant_sim, sensor_driver, controller (fuzzy-PID) and planner in one process on one
EventsExecutor, tracking the constant-forging reference; timed from the reference to the end
of the run (bring-up excluded).  Measured in both layouts (driver and controller as two
nodes joined by /hammer/state, as `make run` runs them; and composed, the state handed over
in-process) and with the recorder in the graph.  Each repeat runs the plant model alone
(bench_plant's forging duty, the "plant_realtime_factor") right before the graphs, so every
ratio compares figures of the same minutes; each figure is the best of REPEATS runs (the
machine's load only ever slows a run down), with the median beside it.

``graph_lockstep_vs_plant`` is the graph's factor over the plant model's.  Beside it,
``plant_node_echo_vs_plant``: plant_sim alone with a node that only answers each A/D frame
with a constant command, the same ratio, which bounds what any graph with plant_sim as a
node over DDS can reach on this machine.
"""
from __future__ import annotations

import statistics
import tempfile
from dataclasses import replace
from pathlib import Path

SIM_S = 20.0
PLANT_SIM_S = 8.0
REPEATS = 5


def _factor(record: bool, composed: bool = False) -> float:
    from hammer_control.cell.experiments import ControllerSetup, experiment
    from hammer_control.cell.runner import run_experiment

    exp = replace(experiment("constant"), duration_s=SIM_S)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag" if record else None
        log = run_experiment(exp, ControllerSetup("fuzzy_pid", "fuzzy_pid"), bag_path=bag,
                             composed=composed)
    return log.realtime_factor


def bench_graph() -> dict:
    from bench_plant import _forging_duty_factor, _node_lockstep_factor

    runs: dict[str, list[float]] = {"plant": [], "separate": [], "composed": [], "recorded": [],
                                    "plant_node_echo": []}
    for _ in range(REPEATS):
        runs["plant"].append(_forging_duty_factor(250.0, PLANT_SIM_S)[0])
        runs["separate"].append(_factor(record=False))
        runs["composed"].append(_factor(record=False, composed=True))
        runs["recorded"].append(_factor(record=True))
        runs["plant_node_echo"].append(_node_lockstep_factor())
    best = {k: max(v) for k, v in runs.items()}
    plant = best["plant"]
    return {
        "graph_lockstep_realtime_factor": best["separate"],
        "graph_lockstep_realtime_factor_median": statistics.median(runs["separate"]),
        "graph_lockstep_composed_realtime_factor": best["composed"],
        "graph_lockstep_composed_realtime_factor_median": statistics.median(runs["composed"]),
        "graph_lockstep_with_recorder_realtime_factor": best["recorded"],
        "graph_lockstep_with_recorder_realtime_factor_median": statistics.median(runs["recorded"]),
        "graph_lockstep_plant_realtime_factor": round(plant, 1),
        "graph_lockstep_vs_plant": round(best["separate"] / plant, 3),
        "graph_lockstep_composed_vs_plant": round(best["composed"] / plant, 3),
        "plant_node_echo_realtime_factor": round(best["plant_node_echo"], 1),
        "plant_node_echo_vs_plant": round(best["plant_node_echo"] / plant, 3),
        "graph_lockstep_sim_s": SIM_S,
        "graph_lockstep_repeats": REPEATS,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(bench_graph(), indent=2))
