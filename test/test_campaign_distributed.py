"""The robustness campaign on a dask.distributed cluster (--scheduler): the same CSV and JSON,
byte for byte, as on the default local pool; a clear error, exit 2, when the scheduler cannot
be reached, has no worker, or has a worker without the project on its path."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from distributed import LocalCluster

from hammer_control.lab import campaign_engine, robustness
from hammer_control.lab.experiments import load_controller_setups

SRC = Path(__file__).resolve().parents[1] / "src"
PROJECT_PATH = os.pathsep.join(str(SRC / name) for name in
                               ("hammer_msgs_py", "hammer_plant", "hammer_sensors", "hammer_control"))
OUTPUTS = ("robustness.csv", "robustness_planner.csv", "robustness.json")
# The smallest campaign with tracking and planner runs: the nominal plant and one drawn
# variant, two controllers on fast forging (4 tracking runs, 2 planner runs).
SMALL = dict(variant_count=1, seed=0, experiments=("fast",), reference=False, planner=True)


def _campaign_files(out: Path, lines: list[str], **engine) -> dict[str, bytes]:
    setups = [s for s in load_controller_setups() if s.label in ("tc", "pid_paper")]
    rows = robustness.run_campaign(setups, **SMALL, progress=lines.append, **engine)
    robustness.write_outputs(rows, out, figure=False)
    return {name: (out / name).read_bytes() for name in OUTPUTS}


def _cluster(n_workers: int) -> LocalCluster:
    # The workers get the project's import path from their environment, as on another host.
    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None,
                        host="127.0.0.1", env={"PYTHONPATH": PROJECT_PATH})


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_campaign_on_a_cluster_gives_the_local_pools_files_byte_for_byte(tmp_path):
    local = _campaign_files(tmp_path / "local", [], jobs=2)
    cluster = _cluster(2)
    try:
        lines: list[str] = []
        distributed = _campaign_files(tmp_path / "dask", lines, scheduler=cluster.scheduler_address)
        # The runs were the cluster's, both kinds.
        ran = set(cluster.scheduler.task_prefixes)
    finally:
        cluster.close()
    assert distributed == local
    assert {"run_tracking", "run_planner"} <= ran
    assert f"(4 runs, dask scheduler {cluster.scheduler_address}: 2 workers, 2 threads)" in lines[0]
    assert lines[-1].startswith("robustness: planner runs 2/2")
    assert local["robustness.csv"].count(b"\n") == 5  # the header and the 4 runs


def test_unreachable_scheduler_is_a_clear_error_with_exit_2(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(campaign_engine, "CONNECT_TIMEOUT_S", 2.0)
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    code = robustness.main(["--scheduler", address, "--variants", "0", "--controllers", "pid_paper",
                            "--no-reference-model", "--no-planner", "--out", str(tmp_path)])
    assert code == 2
    assert f"robustness: error: cannot reach the dask scheduler at {address} within 2 s" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_scheduler_without_workers_is_a_clear_error():
    cluster = _cluster(0)
    try:
        with pytest.raises(campaign_engine.EngineError, match="has no worker after 1 s"):
            with campaign_engine.dask_scheduler(cluster.scheduler_address, timeout_s=1.0):
                pass
    finally:
        cluster.close()


def test_worker_without_the_project_on_its_path_is_named(tmp_path):
    cluster = _cluster(0)  # the scheduler here, with the project
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    worker = subprocess.Popen([str(Path(sys.executable).parent / "dask"), "worker", cluster.scheduler_address,
                               "--no-nanny", "--nthreads", "1", "--no-dashboard", "--name", "bare"],
                              cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    try:
        deadline = time.monotonic() + 120.0  # a worker's start on two busy cores
        while not cluster.scheduler.workers and time.monotonic() < deadline and worker.poll() is None:
            time.sleep(0.2)
        assert cluster.scheduler.workers, "the bare worker never joined"
        setups = [s for s in load_controller_setups() if s.label == "pid_paper"]
        with pytest.raises(campaign_engine.EngineError,
                           match=r"dask worker\(s\) tcp://\S+ cannot import the project \(No module named "
                                 r"'hammer_control'\): start them with the workspace on the PYTHONPATH"):
            robustness.run_campaign(setups, 0, experiments=("fast",), reference=False, planner=False,
                                    progress=lambda _line: None, scheduler=cluster.scheduler_address)
    finally:
        os.killpg(worker.pid, signal.SIGKILL)
        worker.wait(timeout=30)
        cluster.close()


@pytest.mark.parametrize("address", ["10.0.0.5:8786", "http://10.0.0.5:8786", "tcp://10.0.0.5",
                                     "tcp://10.0.0.5:99999", "tcp://:8786", "tcp://10.0.0.5:8786/x",
                                     "tls://10.0.0.5:8786"])
def test_malformed_scheduler_address_is_refused(address, capsys):
    with pytest.raises(SystemExit) as stop:
        robustness.main(["--scheduler", address])
    assert stop.value.code == 2
    assert f"scheduler address {address!r}: " in capsys.readouterr().err


def test_jobs_and_scheduler_exclude_each_other(capsys):
    with pytest.raises(SystemExit) as stop:
        robustness.main(["--jobs", "2", "--scheduler", "tcp://127.0.0.1:8786"])
    assert stop.value.code == 2
    assert "--jobs and --scheduler exclude each other" in capsys.readouterr().err
