"""Run every benchmark and write results/bench.json (``make bench``).

Each ``bench_*.py`` module beside this file exposes one ``bench_*()`` function returning a
dict of figures; they are merged into one JSON object with the machine it ran on, and
with when each module ran (``module_runs``: its start, UTC, and its duration; with ``--only``
the other modules keep their figures and their entry, so a file of several runs says which
figure comes from which).  A failing benchmark is reported and makes the command exit 1.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
ORDER = ("bench_plant", "bench_control", "bench_sensors", "bench_estop", "bench_graph",
         "bench_recorder", "bench_realtime", "bench_cell_strike", "bench_cli_load", "bench_hmi",
         "bench_veth", "bench_fuzz", "bench_startup")


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="bench", description=__doc__)
    parser.add_argument("--only", nargs="*", default=None, help="run only these modules")
    parser.add_argument("--out", default=str(ROOT / "results" / "bench.json"))
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE))
    out_path = Path(args.out)
    results: dict = {}
    if out_path.exists() and args.only:
        results = json.loads(out_path.read_text())  # keep figures of modules not re-run
    failed = []
    for name in ORDER:
        if args.only and name not in args.only:
            continue
        if not (HERE / f"{name}.py").exists():
            continue
        print(f"[bench] {name} ...", flush=True)
        started_utc = _utc_now()
        start = time.perf_counter()
        try:
            module = importlib.import_module(name)
            figures = getattr(module, name)()
        except Exception:  # report and go on: one broken benchmark must not hide the others
            traceback.print_exc()
            failed.append(name)
            continue
        results.update(figures)
        results.setdefault("module_runs", {})[name] = {
            "started_utc": started_utc, "seconds": round(time.perf_counter() - start, 1)}
        print(f"[bench] {name}: {json.dumps(figures)} ({time.perf_counter() - start:.1f} s)",
              flush=True)
    results["machine"] = {"cpus": os.cpu_count(), "python": platform.python_version(),
                          "platform": platform.platform(),
                          "date_utc": _utc_now()}
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(f"[bench] wrote {out_path}")
    if failed:
        print(f"[bench] failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
