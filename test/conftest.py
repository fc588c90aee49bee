"""Fixtures shared by every test: a private DDS domain per test run, and per-test rclpy contexts;
and the rules that keep a run from hanging or passing with tests left out.

The domain is claimed with an exclusive lock on a file in the temp directory, so two test
runs on one machine (two ``make test`` at once) never share a domain and never see each
other's nodes.  Child processes inherit it through the environment.

Every test is bounded in time: HAMMER_TEST_TIMEOUT_S (default 600 s; 0 or less: no bound)
for its whole protocol, setup, call and teardown.  A few seconds before the limit the
test's child processes are SIGKILLed, with their process groups: every process whose
environment holds this run's marker (HAMMER_TEST_RUN, set here, so inherited by all of
them, orphans too) and whatever is still below pytest.  At the limit, the standard
library's ``faulthandler.dump_traceback_later(limit, exit=True)`` prints every thread's
traceback and ends pytest with exit status 1, whatever the test is stuck in (no Python
code needs to run for that).  A test that ended between the two has failed all the same.

With CI set (CI=true, as .ci/run and CI set it) a skipped test fails the run: a skip in a
test's setup or call becomes that test's failure, with the skip's reason; a module skipped
whole (pytest.importorskip) is listed at the end and makes the exit status 1.  An expected
failure (xfail) is not a skip.
"""
from __future__ import annotations

import faulthandler
import os
import threading
import time

import pytest

from installed import descendants, kill_processes, marked_processes

TIMEOUT_ENV = "HAMMER_TEST_TIMEOUT_S"
DEFAULT_TIMEOUT_S = 600.0
RUN_MARKER_ENV = "HAMMER_TEST_RUN"
_state: dict = {"stderr_fd": None, "expired": set(), "failed": set(), "collect_skips": []}


def per_test_limit_s() -> float:
    """The per-test limit in seconds (HAMMER_TEST_TIMEOUT_S, default 600; <= 0: none)."""
    value = os.environ.get(TIMEOUT_ENV, "").strip()
    return float(value) if value else DEFAULT_TIMEOUT_S


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def pytest_configure(config):
    # xdist workers or nested runs inherit the parent's claim.
    if "HAMMER_TEST_DOMAIN" not in os.environ:
        from hammer_msgs_py.runtime import claim_free_domain

        os.environ["HAMMER_TEST_DOMAIN"] = str(claim_free_domain())
    os.environ["ROS_DOMAIN_ID"] = os.environ["HAMMER_TEST_DOMAIN"]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    # As a node's process does at start: the localhost profile for this process's own
    # participants (every one, whichever test makes the first) and its children's.
    from hammer_msgs_py.runtime import apply_fastdds_profile

    apply_fastdds_profile()
    os.environ.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "1")
    os.environ.setdefault("MPLBACKEND", "Agg")
    # The run's own config and state folders: the page's accounts file and the records
    # database default under them, so a test never reads or writes the user's (and an
    # account left by one test never puts another test's page behind a log-in).
    if "HAMMER_TEST_HOME" not in os.environ:
        import tempfile

        home = tempfile.mkdtemp(prefix="hammer_test_home_")
        os.environ["HAMMER_TEST_HOME"] = home
        os.environ["XDG_CONFIG_HOME"] = os.path.join(home, "config")
        os.environ["XDG_STATE_HOME"] = os.path.join(home, "state")
        os.environ.pop("HAMMER_RECORDS_URL", None)
    # This run's own marker (never a parent run's), inherited by every process it starts.
    os.environ[RUN_MARKER_ENV] = f"{os.getpid()}-{time.time_ns()}"
    # The real stderr (capture is suspended while plugins are configured): what a timed-out
    # test's tracebacks are written to, not the capture file that dies with the process.
    if _state["stderr_fd"] is None:
        _state["stderr_fd"] = os.dup(2)


def _say(text: str) -> None:
    try:
        os.write(_state["stderr_fd"] if _state["stderr_fd"] is not None else 2, text.encode())
    except OSError:
        pass


def kill_run_children() -> tuple[set[int], set[int]]:
    """SIGKILL every process this run started (by its marker, or below pytest) with the
    process groups they lead; (those killed, those still there after a bounded wait)."""
    pids = marked_processes(env_marker=f"{RUN_MARKER_ENV}={os.environ[RUN_MARKER_ENV]}")
    pids |= descendants(os.getpid())
    return pids, kill_processes(pids, wait_s=2.0)


def _expire(nodeid: str, limit: float) -> None:
    _state["expired"].add(nodeid)
    _say(f"\n\n{nodeid}: still running near its {limit:g} s limit ({TIMEOUT_ENV}): "
         "killing the run's child processes; the run ends at the limit\n")
    try:
        killed, left = kill_run_children()
        _say(f"killed {sorted(killed)}" + (f"; still there: {sorted(left)}" if left else "") + "\n")
    except Exception as exc:  # the hard limit still follows
        _say(f"killing the children failed: {exc!r}\n")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Arm the per-test hard limit around the test's whole protocol, cancelled after."""
    limit = per_test_limit_s()
    if limit <= 0:
        return (yield)
    lead = min(10.0, 0.2 * limit)
    killer = threading.Timer(limit - lead, _expire, (item.nodeid, limit))
    killer.daemon = True
    stderr_fd = _state["stderr_fd"] if _state["stderr_fd"] is not None else 2
    faulthandler.dump_traceback_later(limit, exit=True, file=stderr_fd)
    killer.start()
    try:
        return (yield)
    finally:
        faulthandler.cancel_dump_traceback_later()
        killer.cancel()


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2])
    return str(longrepr)


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    report = yield
    if (item.nodeid in _state["expired"] and report.when == "teardown"
            and item.nodeid not in _state["failed"] and not report.failed):
        report.outcome = "failed"
        report.longrepr = (f"{item.nodeid} ran into its {per_test_limit_s():g} s limit "
                           f"({TIMEOUT_ENV}); its child processes were killed")
    if in_ci() and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        report.longrepr = (f"skipped with CI={os.environ.get('CI')}, where every test must run: "
                           f"{_skip_reason(report)}")
    if report.failed:
        _state["failed"].add(item.nodeid)
    return report


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_make_collect_report(collector):
    report = yield
    if in_ci() and report.skipped:
        _state["collect_skips"].append(f"{report.nodeid}: {_skip_reason(report)}")
    return report


def pytest_terminal_summary(terminalreporter):
    if _state["collect_skips"]:
        terminalreporter.section(f"skipped whole with CI={os.environ.get('CI')} (a failure)", red=True)
        for line in _state["collect_skips"]:
            terminalreporter.line(line)


def pytest_sessionfinish(session, exitstatus):
    if _state["collect_skips"] and exitstatus in (pytest.ExitCode.OK, pytest.ExitCode.NO_TESTS_COLLECTED):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture
def ros_context():
    """A fresh rclpy Context on the run's private domain, shut down whatever the test does."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def executor(ros_context):
    """EventsExecutor where it works, SingleThreadedExecutor otherwise; nodes destroyed after."""
    from hammer_msgs_py.runtime import close_nodes, make_executor

    kind = os.environ.get("HAMMER_TEST_EXECUTOR", "events")
    ex = make_executor(ros_context, kind)
    try:
        yield ex
    finally:
        close_nodes(ex, ex.get_nodes())
        ex.shutdown()


def spin_until(executor, predicate, timeout_s: float = 5.0, step_s: float = 0.01) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout_s`` (wall) passes."""
    from hammer_msgs_py.runtime import spin_until as runtime_spin_until

    return runtime_spin_until(executor, predicate, timeout_s, step_s)


def call_service(executor, client, request, timeout_s: float = 5.0):
    """Call ``client`` with ``request`` once its service is ready; spin until the response."""
    assert spin_until(executor, client.service_is_ready, timeout_s), client.srv_name
    future = client.call_async(request)
    assert spin_until(executor, future.done, timeout_s), client.srv_name
    return future.result()


def call_trigger(executor, node, service_name: str, timeout_s: float = 5.0):
    """Call the std_srvs/Trigger service ``service_name`` from ``node``; the response."""
    from std_srvs.srv import Trigger

    return call_service(executor, node.create_client(Trigger, service_name), Trigger.Request(),
                        timeout_s)


def spin_for(executor, duration_s: float, step_s: float = 0.01) -> None:
    """Spin ``executor`` for ``duration_s`` of wall time."""
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=step_s)


@pytest.fixture
def processes(tmp_path):
    """Installed executables started as `ros2 run` would (test/installed.py), all stopped
    after the test, their logs printed."""
    from installed import Processes

    procs = Processes(tmp_path)
    try:
        yield procs
    finally:
        procs.stop()
        print(procs.logs())


@pytest.fixture
def client(ros_context, executor):
    """A CellClient (hammer_control.hmi.cell_client) on a node of this test: the cell driven
    through the contract only, as cellctl or an HMI would."""
    import rclpy

    from hammer_control.hmi.cell_client import CellClient

    node = rclpy.create_node("cell_test_client", context=ros_context)
    executor.add_node(node)
    return CellClient(node, executor)
