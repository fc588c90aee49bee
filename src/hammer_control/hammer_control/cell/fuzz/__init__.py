"""Seeded fuzzer of every input of the cell (docs/FUZZING.md).

``run_fuzz(seed, inputs)`` feeds ``inputs`` corrupted inputs to the code that takes them:
the nodes' subscription callbacks, parameter and service handlers (nodes built in-process),
the contract's adapters, and the readers of every file the project reads; then a
graph-level sample publishes bad messages on the live topics of running nodes and checks
each node is still alive, still publishing, and counted the refusal on /diagnostics.
The same seed gives the same inputs and the same counts.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Callable

from .core import Tally, run_schedule

# Inputs of the graph-level sample per 1000 of the run (at least one per subscribed topic).
GRAPH_INPUTS_PER_1000 = 2


def run_fuzz(seed: int, inputs: int, *, graph_inputs: int | None = None,
             progress: Callable[[str], None] | None = None) -> dict:
    """Fuzz ``inputs`` inputs in total (the graph sample's included); the counts as a dict:
    ``fuzz_inputs``, ``fuzz_refused``, ``fuzz_accepted``, ``fuzz_crashes`` (of which
    ``fuzz_crashes_known``: in code being rewritten elsewhere), ``targets`` (name ->
    tried/refused/accepted/crashes/known_crashes, and ``refuses``: false where refusing
    nothing is the documented behaviour), ``crashes`` (the first few, with input and
    traceback) and ``seconds``."""
    from .adapters import adapter_targets
    from .files import FileHarness
    from .graph import graph_sample, graph_topic_count
    from .nodes import NodeHarness, isolated_context

    started = time.perf_counter()
    if graph_inputs is None:
        graph_inputs = max(graph_topic_count(), inputs * GRAPH_INPUTS_PER_1000 // 1000)
    graph_inputs = min(graph_inputs, inputs)
    tally = Tally()
    with tempfile.TemporaryDirectory(prefix="hammer_fuzz_") as tmp:
        work = Path(tmp)
        with isolated_context() as context:
            files = FileHarness(work)
            nodes = NodeHarness(context, work, files.bag)
            try:
                files.driver_node = nodes.nodes.get("sensor_driver")
                files.player_context = context
                targets = nodes.targets() + adapter_targets() + files.targets()
                run_schedule(targets, seed, inputs - graph_inputs, tally, progress)
            finally:
                nodes.close()
        if graph_inputs:
            graph_sample(seed, graph_inputs, tally, work, progress)
    result = tally.totals()
    result.update(seed=seed, seconds=round(time.perf_counter() - started, 2),
                  targets={name: s.as_dict() for name, s in sorted(tally.targets.items())},
                  crashes=tally.crash_reports)
    return result
