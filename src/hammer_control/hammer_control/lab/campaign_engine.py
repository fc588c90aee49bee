"""Where the robustness campaign's runs execute: a local process pool (the default), or the
workers of a running dask.distributed scheduler (``--scheduler tcp://host:port``).

Both engines hand back each run's result in task order, so the campaign's rows, and with
them its CSV and JSON, are the same whichever engine ran them. The dask scheduler and its
workers unpickle the tasks by importing the project: start them with the workspace on their
PYTHONPATH, e.g. ``. install/setup.sh && dask worker tcp://host:8786 --nworkers 2 --nthreads 1``
(docs/CONTROL.md, "Robustness campaign"); the campaign checks that before it submits.
"""
from __future__ import annotations

import multiprocessing
import pkgutil
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

# How long the scheduler may take to answer, and to have a worker, before the campaign gives up.
CONNECT_TIMEOUT_S = 10.0
SCHEDULER_SCHEME = "tcp"  # tls:// would need certificates, which the campaign has no options for

Mapper = Callable[[Callable[[Any], Any], Sequence[Any]], Iterable[Any]]


class EngineError(RuntimeError):
    """The engine cannot run the campaign: the scheduler unreachable, without workers, or the
    scheduler or a worker that cannot import the project."""


@dataclass(frozen=True)
class Engine:
    map: Mapper       # (function, tasks) -> the results, in task order
    description: str  # for the campaign's first progress line


def scheduler_address(text: str) -> str:
    """``text`` if it is a scheduler's address (tcp://, a host and a port); else ValueError."""
    try:
        parts = urlsplit(text.strip())
        port = parts.port
    except ValueError as error:  # a port out of range or not a number
        raise ValueError(f"scheduler address {text!r}: {error}") from None
    if parts.scheme != SCHEDULER_SCHEME or not parts.hostname or port is None or port == 0 \
            or parts.path not in ("", "/") or parts.query or parts.fragment:
        raise ValueError(f"scheduler address {text!r}: expected tcp://HOST:PORT, e.g. tcp://10.0.0.5:8786")
    return text.strip()


@contextmanager
def local_pool(jobs: int) -> Iterator[Engine]:
    """``jobs`` worker processes on this machine (in this process for ``jobs`` <= 1)."""
    description = f"{jobs} jobs"
    if jobs <= 1:
        yield Engine(map, description)
        return
    # spawn: the caller (the cell) may hold ROS threads, which a fork would copy half-way.
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield Engine(pool.map, description)


@contextmanager
def dask_scheduler(address: str, timeout_s: float | None = None) -> Iterator[Engine]:
    """The workers of the dask.distributed scheduler at ``address``; EngineError when it does
    not answer, or has no worker, within ``timeout_s`` (default CONNECT_TIMEOUT_S)."""
    timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
    # Heavy (about 2 s: tornado, msgpack, ...) and only needed with --scheduler: the default
    # local pool never loads it.
    from distributed import Client

    try:
        client = Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError) as error:
        raise EngineError(f"cannot reach the dask scheduler at {address} within {timeout_s:g} s ({error}); "
                          "is `dask scheduler` running there and the port open?") from None
    with client:
        try:
            client.wait_for_workers(1, timeout=timeout_s)
        except (OSError, TimeoutError):
            raise EngineError(f"the dask scheduler at {address} has no worker after {timeout_s:g} s; "
                              "start some with `dask worker " + address + "`") from None
        threads = client.nthreads()
        yield Engine(lambda function, tasks: _in_order(client, function, tasks),
                     f"dask scheduler {address}: {len(threads)} workers, {sum(threads.values())} threads")


_START_WITH_THE_PROJECT = "with the workspace on the PYTHONPATH (. install/setup.sh, docs/CONTROL.md)"


def _check_importable(client: Any, function: Callable[[Any], Any]) -> None:
    """EngineError unless the scheduler and every worker import ``function`` (both unpickle
    the tasks with it); resolved by a standard-library function, which they all have."""
    name = f"{function.__module__}:{function.__qualname__}"
    try:
        client.run_on_scheduler(pkgutil.resolve_name, name)
    except ImportError as error:
        raise EngineError(f"the dask scheduler cannot import the project ({error}): "
                          f"start it {_START_WITH_THE_PROJECT}") from None
    answers = client.run(pkgutil.resolve_name, name, on_error="return")
    failed = {worker: answer for worker, answer in answers.items() if isinstance(answer, BaseException)}
    if failed:
        raise EngineError(f"dask worker(s) {', '.join(sorted(failed))} cannot import the project "
                          f"({next(iter(failed.values()))}): start them {_START_WITH_THE_PROJECT}")


def _importable(function: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """``function`` as its module's import name knows it: under ``python -m`` the campaign's
    functions live in ``__main__``, which the scheduler and the workers do not have."""
    spec = getattr(sys.modules["__main__"], "__spec__", None)
    if function.__module__ == "__main__" and spec is not None:
        resolved: Callable[[Any], Any] = pkgutil.resolve_name(f"{spec.name}:{function.__qualname__}")
        return resolved
    return function


def _in_order(client: Any, function: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[Any]:
    """Every task submitted at once, the results handed back in task order (as Executor.map)."""
    function = _importable(function)
    _check_importable(client, function)
    # pure=False: equal tasks are still separate runs, as in the local pool.
    futures = client.map(function, list(tasks), pure=False)
    try:
        for future in futures:
            yield future.result()
    except ImportError as error:  # a worker that joined after the check
        raise EngineError(f"a dask worker cannot import the project ({error}): "
                          f"start it {_START_WITH_THE_PROJECT}") from None
    finally:
        client.cancel(futures)  # nothing left running on the cluster after an error
