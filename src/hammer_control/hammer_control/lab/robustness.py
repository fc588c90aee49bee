"""Robustness campaign: every controller on constant and fast forging over seeded plant variants.

    python -m hammer_control.lab.robustness [--variants 30] [--seed 0] [--jobs 2 | --scheduler ADDRESS] [--out DIR]

Runs in the simulation harness (:mod:`hammer_control.lab.harness`: reduced plant, sensor driver
core, cascade controller, the reference through the reference generator, 250 Hz; no ROS):
- variant 0 is the nominal plant, variants 1..N are drawn from ``RANGES`` (uniform, from
  ``numpy.random.default_rng(seed)``; the sensor-noise seed of variant k is k);
- the compressible reference model (:mod:`hammer_plant.reference_plant`) at nominal, as variant
  ``reference``;
- the planner's delivered-energy MAE after three learning blows on every reduced-model
  variant (the planner commissioned once on the nominal plant, as at hand-over; then the
  plant drifts): continuous blows at ``PLANNER_LEVEL`` of the maximum energy.
Writes ``robustness.csv`` (one row per controller, experiment and variant, with the
variant's parameters), ``robustness_planner.csv``, ``robustness.json`` (the summary) and
``robustness.png`` (box plots of Imax and Isd per controller) into ``--out``
(default: the directory results/latest points at).  Deterministic for a seed, whatever
``--jobs``, and the same on a dask.distributed cluster (``--scheduler tcp://host:port``: the
runs spread over its workers; the scheduler and the workers need the workspace on their
PYTHONPATH; see :mod:`hammer_control.lab.campaign_engine`).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hammer_plant.params import PlantParams

from hammer_control.lab import planner_evaluation as evaluation
from hammer_control.lab.campaign_engine import EngineError, dask_scheduler, local_pool, scheduler_address
from hammer_control.lab.experiments import CONTROLLER_LABELS, ControllerSetup, experiment, load_controller_setups
from hammer_control.lab.harness import track
from hammer_control.lab.indices import tracking_indices
from hammer_control.lab.planner_closed_loop import ClosedLoop, run_program
from hammer_control.lab.plant_variants import (RANGES, REFERENCE_SUBSTEP_S, VARIANT_COLUMNS, Range,
                                               draw_variants, plant_setup, reference_variant)
from hammer_control.lab.results_dir import latest_results_dir
from hammer_control.lab.robustness_report import robustness_figure, summarise, text_summary
from hammer_control.planner.blow_sequencer import BlowProgram
from hammer_control.planner.energy_policies import ContinuousBlows
from hammer_control.planner.program_config import PlannerConfig

EXPERIMENT_NAMES = ("constant", "fast")
SETTLED_AFTER_S = 1.0
DEFAULT_VARIANTS = 30


def run_tracking(task: tuple) -> dict:
    """One controller on one experiment and variant; the row of robustness.csv."""
    label, mode, parameters, experiment_name, variant, substep_s = task
    exp = experiment(experiment_name)
    run = track(ControllerSetup(label, mode, parameters).config(), exp.reference(0.004),
                plant_setup(variant, substep_s), sensor="driver")
    idx = tracking_indices(run.reference_m, run.truth_m, run.current_ma)
    # The start from rest against a reference already at speed, apart: Imax from t = 1 s on.
    settled = tracking_indices(run.reference_m, run.truth_m, run.current_ma, mask=run.time_s >= SETTLED_AFTER_S)
    return {"controller": label, "experiment": experiment_name, **idx.as_row(),
            "imax_after_1s_mm": settled.imax_mm, **variant}


PLANNER_LEVEL = 0.6


def run_planner(task: tuple) -> dict:
    """The planner's energy MAE on one variant (blows after three learning ones)."""
    config, variant = task
    top = config.max_energy_j(evaluation.BILLET_HEIGHT_M)
    requested = PLANNER_LEVEL * top * 0.999  # just inside the limit, as the evaluation's
    loop = ClosedLoop(ram_height_m=evaluation.START_HEIGHT_M, workpiece_height_m=evaluation.BILLET_HEIGHT_M,
                      measured=True, plant=plant_setup(variant))
    rate = min(evaluation.EVAL_RATE_PER_MIN, evaluation.max_rate_per_min(config, requested))
    blows = evaluation.LEARNING_BLOWS + evaluation.SCORED_BLOWS
    program = BlowProgram(config, ContinuousBlows(requested, rate, blows), evaluation.BILLET_HEIGHT_M)
    result = run_program(loop, program, max_time_s=30.0)
    delivered = [o.true_energy_j for o in result.outcomes]
    scored = [abs(100.0 * (e - requested) / requested) for e in delivered[evaluation.LEARNING_BLOWS:]]
    mae = sum(scored) / len(scored) if len(scored) == evaluation.SCORED_BLOWS else float("nan")
    return {"variant": variant["variant"], "requested_j": requested, "blows": len(delivered),
            "energy_mae_pct": mae, **{k: variant[k] for k in VARIANT_COLUMNS}}


def tracking_tasks(setups, variants, experiments=EXPERIMENT_NAMES, reference=True,
                   reference_substep_s: float = REFERENCE_SUBSTEP_S) -> list[tuple]:
    """The runs, the reference model's first (the slowest: started first, they share the workers)."""
    tasks = []
    first = [reference_variant()] if reference else []
    for variant in first + list(variants):
        for exp in experiments:
            for s in setups:
                tasks.append((s.label, s.mode, dict(s.parameters), exp, variant, reference_substep_s))
    return tasks


def _map(function, tasks, engine_map, progress, what: str):
    """Results in task order (deterministic whatever the engine), a progress line per tenth."""
    results = []
    step = max(1, len(tasks) // 10)
    start = time.perf_counter()
    mapped = engine_map(function, tasks)
    for n, row in enumerate(mapped, 1):
        results.append(row)
        if n % step == 0 or n == len(tasks):
            progress(f"robustness: {what} {n}/{len(tasks)} ({time.perf_counter() - start:.0f} s)")
    return results


def commissioned_planner():
    """The planner commissioned on the nominal plant with the sensor chain (the evaluation's)."""
    config, _ = evaluation.commission(PlannerConfig(), PlantParams(), measured=True)
    return config


def run_campaign(setups, variant_count: int = DEFAULT_VARIANTS, seed: int = 0, jobs: int = 2,
                 experiments=EXPERIMENT_NAMES, reference: bool = True, planner: bool = True,
                 reference_substep_s: float = REFERENCE_SUBSTEP_S, progress=print,
                 scheduler: str | None = None) -> dict:
    """The campaign's rows: {"tracking": [...], "planner": [...]}; on ``jobs`` local processes,
    or on the workers of the dask scheduler at ``scheduler`` (then ``jobs`` is not used)."""
    variants = draw_variants(variant_count, seed)
    tasks = tracking_tasks(setups, variants, experiments, reference, reference_substep_s)
    with (dask_scheduler(scheduler) if scheduler is not None else local_pool(jobs)) as engine:
        progress(f"robustness: {len(setups)} controllers x {len(experiments)} experiments x "
                 f"{len(variants)} variants{' + the reference model' if reference else ''} "
                 f"({len(tasks)} runs, {engine.description})")
        return _campaign(tasks, variants, planner, engine.map, progress)


def _campaign(tasks, variants, planner, engine_map, progress) -> dict:
    rows = {"tracking": _map(run_tracking, tasks, engine_map, progress, "tracking runs"), "planner": []}
    if planner:
        config = commissioned_planner()
        rows["planner"] = _map(run_planner, [(config, v) for v in variants], engine_map, progress, "planner runs")
    return rows


def write_csv(rows: list[dict], path: Path) -> None:
    if not rows:
        path.write_text("")
        return
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})


def read_csv(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    numeric = {"imean_mm", "imax_mm", "isd_mm", "ico", "imax_after_1s_mm", "energy_mae_pct", "requested_j",
               *VARIANT_COLUMNS}
    return [{k: (float(v) if k in numeric else v) for k, v in row.items()} for row in rows]


def write_outputs(rows: dict, out: Path, figure: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows["tracking"], out / "robustness.csv")
    write_csv(rows["planner"], out / "robustness_planner.csv")
    summary = summarise(rows["tracking"], rows["planner"])
    (out / "robustness.json").write_text(json.dumps(summary, indent=2) + "\n")
    if figure:
        robustness_figure(rows["tracking"], out / "robustness.png")
    return summary


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hammer_control.lab.robustness", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", type=int, default=DEFAULT_VARIANTS,
                        help=f"plant variants drawn beside the nominal one (default {DEFAULT_VARIANTS})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the variants' draw (default 0)")
    parser.add_argument("--jobs", type=int, default=None,
                        help="worker processes on this machine (default: 2, or 1 on one core)")
    parser.add_argument("--scheduler", metavar="ADDRESS", default=None,
                        help="run on the workers of the dask.distributed scheduler at ADDRESS "
                             "(tcp://host:port) instead; it and its workers need the workspace on their PYTHONPATH")
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLER_LABELS),
                        choices=list(CONTROLLER_LABELS), metavar="NAME")
    parser.add_argument("--no-reference-model", action="store_true",
                        help="skip the compressible reference model's runs")
    parser.add_argument("--no-planner", action="store_true", help="skip the planner's energy runs")
    parser.add_argument("--reference-substep-s", type=float, default=REFERENCE_SUBSTEP_S,
                        help=f"integration substep of the reference model (default {REFERENCE_SUBSTEP_S:g} s; "
                             "its own default, 2e-5 s, takes several times longer)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output directory (default: the one results/latest points at)")
    args = parser.parse_args(argv)
    if args.jobs is not None and args.scheduler is not None:
        parser.error("--jobs and --scheduler exclude each other (the scheduler's workers run the campaign)")
    if args.jobs is None:
        args.jobs = min(2, os.cpu_count() or 1)
    if args.variants < 0 or args.jobs < 1 or not 1e-6 <= args.reference_substep_s <= 1e-3:
        parser.error("--variants must be >= 0, --jobs >= 1, --reference-substep-s within [1e-6, 1e-3] s")
    if args.scheduler is not None:
        try:
            args.scheduler = scheduler_address(args.scheduler)
        except ValueError as error:
            parser.error(str(error))
    out = args.out if args.out is not None else latest_results_dir(Path("results"))
    setups = [s for s in load_controller_setups() if s.label in args.controllers]
    start = time.perf_counter()
    try:
        rows = run_campaign(setups, args.variants, args.seed, args.jobs, reference=not args.no_reference_model,
                            planner=not args.no_planner, reference_substep_s=args.reference_substep_s,
                            progress=lambda s: print(s, flush=True), scheduler=args.scheduler)
    except EngineError as error:
        print(f"robustness: error: {error}", file=sys.stderr, flush=True)
        return 2
    summary = write_outputs(rows, out)
    print(text_summary(summary))
    print(f"robustness: {time.perf_counter() - start:.0f} s -> {out}/robustness.csv, robustness_planner.csv, "
          "robustness.json, robustness.png", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
