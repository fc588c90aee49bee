"""Fixtures shared by every test: a private DDS domain per test run, and per-test rclpy contexts.

The domain is claimed with an exclusive lock on a file in the temp directory, so two test
runs on one machine (two ``make test`` at once) never share a domain and never see each
other's nodes.  Child processes inherit it through the environment.
"""
from __future__ import annotations

import os
import time

import pytest


def pytest_configure(config):
    # xdist workers or nested runs inherit the parent's claim.
    if "HAMMER_TEST_DOMAIN" not in os.environ:
        from hammer_msgs_py.runtime import claim_free_domain

        os.environ["HAMMER_TEST_DOMAIN"] = str(claim_free_domain())
    os.environ["ROS_DOMAIN_ID"] = os.environ["HAMMER_TEST_DOMAIN"]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "1")
    os.environ.setdefault("MPLBACKEND", "Agg")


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
    """A CellClient (hammer_control.cell.client) on a node of this test: the cell driven
    through the contract only, as cellctl or an HMI would."""
    import rclpy

    from hammer_control.cell.client import CellClient

    node = rclpy.create_node("cell_test_client", context=ros_context)
    executor.add_node(node)
    return CellClient(node, executor)
