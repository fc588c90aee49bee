"""Tune the PID gains reproducibly: ``python -m hammer_control.cell.tune_pid``.

Method: Nelder-Mead (scipy) over (kp, ki, kd), started from the paper's gains, minimising
the RMS tracking error of the true ram position on the constant-forging reference
(0.06 sin(0.5 pi t) + 0.3 m, 8 s) in the plain-Python closed loop (plant model + the same
controller core the node runs, sensor noise seed 0).  The step and fast-forging experiments
are not seen by the optimiser: they validate the tuned gains, so the comparison with
fuzzy-PID (whose initial gains stay the paper's) is fair.  The result is written to
``config/pid_tuned.yaml`` of this package, which the cell loads.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import yaml

# Written into the source tree; installed with the package into share/hammer_control/config.
SOURCE_CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
TUNED_FILE_NAME = "pid_tuned.yaml"
TUNED_FILE = SOURCE_CONFIG_DIR / TUNED_FILE_NAME


def tuned_file() -> Path:
    """The tuned-gains file: the source tree's when run from it, else the installed one."""
    if TUNED_FILE.exists():
        return TUNED_FILE
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("hammer_control")) / "config" / TUNED_FILE_NAME
    except (ImportError, LookupError):
        return TUNED_FILE
TRAINING_REFERENCE = "constant"
VALIDATION_REFERENCES = ("step", "fast")
GAIN_BOUNDS = {"kp": (0.0, 5000.0), "ki": (-50000.0, 50000.0), "kd": (-200.0, 200.0)}


def rms_error_mm(gains: dict, reference: str = TRAINING_REFERENCE) -> float:
    from ..closed_loop import run
    from ..controllers import ControllerConfig

    for name, (low, high) in GAIN_BOUNDS.items():
        if not low <= gains[name] <= high:
            return 1e6  # outside the search box: refuse without simulating
    cfg = replace(ControllerConfig(), **gains)
    result = run("pid", reference, config=cfg, seed=0)
    if not result.get("reached", True):
        return 1e6
    return math.hypot(result["Isd_mm"], result["Imean_mm"])


def tune(max_evaluations: int = 200, progress=print) -> dict:
    from scipy.optimize import minimize

    from ..controllers import ControllerConfig

    base = ControllerConfig()
    x0 = [base.kp, base.ki, base.kd]
    count = {"n": 0}

    def objective(x):
        count["n"] += 1
        value = rms_error_mm(dict(kp=x[0], ki=x[1], kd=x[2]))
        if count["n"] % 10 == 0:
            progress(f"  evaluation {count['n']}: kp {x[0]:.1f} ki {x[1]:.1f} kd {x[2]:.2f} "
                     f"-> {value:.3f} mm")
        return value

    res = minimize(objective, x0, method="Nelder-Mead",
                   options={"maxfev": max_evaluations, "xatol": 0.5, "fatol": 0.01,
                            "initial_simplex": [x0, [x0[0] * 2, x0[1], x0[2]],
                                                [x0[0], x0[1] * 2, x0[2]], [x0[0], x0[1], 5.0]]})
    gains = {"kp": float(res.x[0]), "ki": float(res.x[1]), "kd": float(res.x[2])}
    return {
        "gains": gains,
        "method": "Nelder-Mead on RMS error of the true ram position, constant-forging reference",
        "training_reference": TRAINING_REFERENCE,
        "objective_rms_mm": float(res.fun),
        "paper_gains_rms_mm": rms_error_mm({"kp": x0[0], "ki": x0[1], "kd": x0[2]}),
        "validation_rms_mm": {ref: rms_error_mm(gains, ref) for ref in VALIDATION_REFERENCES},
        "evaluations": int(count["n"]),
    }


def load_tuned_gains(path: Path | None = None) -> dict:
    """The tuned gains {kp, ki, kd}; a clear error if the file is missing or corrupt."""
    from hammer_msgs_py import ContractError

    path = tuned_file() if path is None else Path(path)
    try:
        data = yaml.safe_load(path.read_text())
        gains = {k: float(data["gains"][k]) for k in ("kp", "ki", "kd")}
    except FileNotFoundError:
        raise ContractError("pid_tuned_file", str(path),
                            "missing: run python -m hammer_control.cell.tune_pid") from None
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        raise ContractError("pid_tuned_file", str(path), f"corrupt ({err})") from None
    for name, value in gains.items():
        low, high = GAIN_BOUNDS[name]
        if not math.isfinite(value) or not low <= value <= high:
            raise ContractError(f"pid_tuned_file.gains.{name}", value, f"outside [{low}, {high}]")
    return gains


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="tune_pid", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=str(TUNED_FILE), help="YAML file to write")
    parser.add_argument("--max-evaluations", type=int, default=200)
    args = parser.parse_args(argv)
    start = time.perf_counter()
    print(f"tuning PID on the {TRAINING_REFERENCE} reference (Nelder-Mead, "
          f"at most {args.max_evaluations} closed-loop runs)", flush=True)
    result = tune(args.max_evaluations, progress=lambda s: print(s, flush=True))
    Path(args.out).write_text(
        "# Generated by python -m hammer_control.cell.tune_pid; do not edit by hand.\n"
        + yaml.safe_dump(result, sort_keys=False))
    g = result["gains"]
    print(f"tuned kp {g['kp']:.2f} ki {g['ki']:.2f} kd {g['kd']:.3f}: RMS {result['objective_rms_mm']:.3f} mm "
          f"(paper gains {result['paper_gains_rms_mm']:.3f} mm); validation "
          + ", ".join(f"{k} {v:.3f} mm" for k, v in result["validation_rms_mm"].items())
          + f"; {time.perf_counter() - start:.0f} s; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
