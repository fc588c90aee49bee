"""Start-up and crash recovery on the project's Fast DDS profile (docs/DEPLOYMENT.md,
"Discovery's timing"): every process gets the profile unless the user chose one; with its
2 s lease a SIGKILLed node leaves the graph within seconds (Fast DDS's default keeps it for
20 s); the start-up name check returns once discovery is through when the name is free, and
still refuses a live duplicate; a controller SIGKILLed and restarted at once is accepted,
and its dead publisher stops counting as a writer.

No bound here is a race: each is what the lease or the check's own bound guarantees, with
a wide margin for a loaded machine.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import spin_until
from hammer_msgs_py import Nodes, Topics
from hammer_msgs_py.runtime import (DISCOVERY_RANGE_ENV, FASTDDS_DEFAULT_ANNOUNCEMENT_S, FASTDDS_PROFILE,
                                    FASTDDS_PROFILE_ENV, FASTDDS_PROFILE_LOCALHOST, NAME_CHECK_WAIT_S, announcement_period_s, apply_fastdds_profile,
                                    fastdds_profile_in_effect, lease_duration_s, name_check_window_s,
                                    taken_node_names)

# Fast DDS's default lease is 20 s; the profile's is 2 s. A killed node gone within this
# shows the profile at work with a wide margin either side.
LEFT_WITHIN_S = 10.0
# A process's start-up on a loaded machine (the controller's: tens of seconds at a load average of 30).
UP_WITHIN_S = 120.0
CHILD_CODE = """
import sys, time
import hammer_msgs_py.runtime  # the project's way into ROS: the profile applies
import rclpy
rclpy.init()
node = rclpy.create_node(sys.argv[1])
while True:
    time.sleep(1.0)
"""


def test_the_project_profile_applies_unless_the_user_chose_one(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert fastdds_profile_in_effect({}) is None            # Fast DDS's defaults
    env: dict[str, str] = {}
    assert apply_fastdds_profile(env) == FASTDDS_PROFILE and env[FASTDDS_PROFILE_ENV] == str(FASTDDS_PROFILE)
    assert FASTDDS_PROFILE.is_file()
    env = {FASTDDS_PROFILE_ENV: "  "}                        # empty: not a choice
    assert apply_fastdds_profile(env) == FASTDDS_PROFILE
    own = tmp_path / "mine.xml"
    env = {FASTDDS_PROFILE_ENV: str(own)}
    assert apply_fastdds_profile(env) == own and env[FASTDDS_PROFILE_ENV] == str(own)
    (tmp_path / "DEFAULT_FASTRTPS_PROFILES.xml").write_text("<dds/>")   # where Fast DDS looks
    env = {}
    assert apply_fastdds_profile(env) == tmp_path / "DEFAULT_FASTRTPS_PROFILES.xml" and env == {}
    # This test process has a profile named (conftest imports the runtime: the project's,
    # unless the user set one), and so every child it starts.
    assert os.environ.get(FASTDDS_PROFILE_ENV, "").strip()


def test_localhost_gets_the_localhost_profile_over_system_default_and_a_child_keeps_it(tmp_path):
    env = {DISCOVERY_RANGE_ENV: "LOCALHOST"}
    assert apply_fastdds_profile(env) == FASTDDS_PROFILE_LOCALHOST
    assert env == {DISCOVERY_RANGE_ENV: "SYSTEM_DEFAULT", FASTDDS_PROFILE_ENV: str(FASTDDS_PROFILE_LOCALHOST)}
    child = dict(env)                                        # a child inherits both
    assert apply_fastdds_profile(child) == FASTDDS_PROFILE_LOCALHOST and child == env
    child[DISCOVERY_RANGE_ENV] = "OFF"                       # a graph in one process: no change
    assert apply_fastdds_profile(child) == FASTDDS_PROFILE_LOCALHOST
    child[DISCOVERY_RANGE_ENV] = "SUBNET"                    # a child sent onto the network
    assert apply_fastdds_profile(child) == FASTDDS_PROFILE and child[DISCOVERY_RANGE_ENV] == "SUBNET"
    # Another tree's copy (the installed one beside the source tree's) counts as the project's.
    other = tmp_path / "install" / FASTDDS_PROFILE.parent.name / FASTDDS_PROFILE.name
    env = {DISCOVERY_RANGE_ENV: "LOCALHOST", FASTDDS_PROFILE_ENV: str(other)}
    assert apply_fastdds_profile(env) == FASTDDS_PROFILE_LOCALHOST
    env = {DISCOVERY_RANGE_ENV: "LOCALHOST", "ROS_STATIC_PEERS": "10.0.0.2"}   # other hosts: rmw's
    assert apply_fastdds_profile(env) == FASTDDS_PROFILE and env[DISCOVERY_RANGE_ENV] == "LOCALHOST"
    own = tmp_path / "mine.xml"                              # a user's own: left as it is, range too
    env = {DISCOVERY_RANGE_ENV: "LOCALHOST", FASTDDS_PROFILE_ENV: str(own)}
    assert apply_fastdds_profile(env) == own and env[DISCOVERY_RANGE_ENV] == "LOCALHOST"


def test_the_two_profiles_agree_on_discovery_and_carry_no_shared_memory():
    import xml.etree.ElementTree as ET

    def read(path):
        root = ET.parse(path).getroot()
        ns = {"d": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
        timing = root.find(".//d:discovery_config", ns)
        timing.tail = None  # the whitespace after it
        types = [t.text for t in root.findall(".//d:transport_descriptor/d:type", ns)]
        builtin = root.find(".//d:useBuiltinTransports", ns).text
        return ET.tostring(timing), types, builtin

    network, localhost = read(FASTDDS_PROFILE), read(FASTDDS_PROFILE_LOCALHOST)
    assert network[0] == localhost[0]
    assert network[1:] == localhost[1:] == (["UDPv4"], "false")
    assert announcement_period_s(FASTDDS_PROFILE_LOCALHOST) == announcement_period_s(FASTDDS_PROFILE)
    assert lease_duration_s(FASTDDS_PROFILE_LOCALHOST) == lease_duration_s(FASTDDS_PROFILE)


def test_a_node_process_opens_no_shared_memory_and_a_plain_participant_still_talks_to_it(ros_context, executor):
    """The node's process (the project's runtime) is on UDPv4 alone; a participant made
    without the project's profile (someone's `ros2` command line: rmw's LOCALHOST set-up,
    shared memory and UDPv4) still finds it and hears its topic."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    child = subprocess.Popen([sys.executable, "-c", TALKER], env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.STDOUT, start_new_session=True)
    try:
        import rclpy

        observer = rclpy.create_node("transport_observer", context=ros_context)
        executor.add_node(observer)
        _wait_up(executor, observer, child, "transport_probe")
        fds = [os.readlink(f"/proc/{child.pid}/fd/{fd}") for fd in os.listdir(f"/proc/{child.pid}/fd")]
        assert not [f for f in fds if f.startswith("/dev/shm/fastrtps")], fds
        env = {k: v for k, v in os.environ.items() if k != FASTDDS_PROFILE_ENV}
        env[DISCOVERY_RANGE_ENV] = "LOCALHOST"
        plain = subprocess.run([sys.executable, "-c", PLAIN_LISTENER], env=env, capture_output=True,
                               text=True, timeout=UP_WITHIN_S)
        assert plain.returncode == 0, plain.stdout + plain.stderr
        assert "heard the probe" in plain.stdout and "shared memory: yes" in plain.stdout, plain.stdout
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


# A node of the project's runtime publishing on a topic every 50 ms.
TALKER = """
import time
import hammer_msgs_py.runtime  # the project's way into ROS: the profile applies
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("transport_probe")
publisher = node.create_publisher(String, "transport_probe_says", 10)
while True:
    publisher.publish(String(data="probe"))
    time.sleep(0.05)
"""
# Without the project's runtime: rclpy as any ROS program starts it, the profile unnamed.
PLAIN_LISTENER = """
import os, time
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("plain_listener")
heard = []
node.create_subscription(String, "transport_probe_says", lambda m: heard.append(m.data), 10)
deadline = time.monotonic() + 60
while not heard and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
fds = [os.readlink("/proc/self/fd/" + fd) for fd in os.listdir("/proc/self/fd")
       if os.path.exists("/proc/self/fd/" + fd)]
print("heard the probe" if heard else "heard nothing")
print("shared memory:", "yes" if any(f.startswith("/dev/shm/fastrtps") for f in fds) else "no")
"""


def test_the_name_check_waits_one_announcement_period_of_the_profile_in_effect(tmp_path):
    assert announcement_period_s(FASTDDS_PROFILE) == 0.25 and lease_duration_s(FASTDDS_PROFILE) == 2.0
    assert name_check_window_s(FASTDDS_PROFILE) < 1.0
    none = tmp_path / "none.xml"
    none.write_text('<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles/></dds>')
    assert announcement_period_s(none) == FASTDDS_DEFAULT_ANNOUNCEMENT_S
    assert announcement_period_s(tmp_path / "missing.xml") == FASTDDS_DEFAULT_ANNOUNCEMENT_S
    slow = tmp_path / "slow.xml"   # a user's profile, without the namespace
    slow.write_text('<dds><profiles><participant profile_name="p" is_default_profile="true"><rtps><builtin>'
                    '<discovery_config><leaseAnnouncement><sec>7</sec><nanosec>500000000</nanosec>'
                    '</leaseAnnouncement></discovery_config></builtin></rtps></participant></profiles></dds>')
    assert announcement_period_s(slow) == 7.5
    assert name_check_window_s(slow) > 7.5


def _child(name: str) -> subprocess.Popen:
    """A node ``name`` in a process of its own, on the source tree (as pytest.ini's path)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    return subprocess.Popen([sys.executable, "-c", CHILD_CODE, name], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True)


def _wait_up(executor, observer, child: subprocess.Popen, name: str) -> None:
    assert spin_until(executor, lambda: child.poll() is not None or _on_graph(observer, name) == 1, UP_WITHIN_S)
    assert child.poll() is None, f"the child {name} exited with {child.returncode}"


def _on_graph(node, name: str) -> int:
    return node.get_node_names_and_namespaces().count((name, "/"))


def test_a_killed_child_leaves_the_graph_within_the_lease(ros_context, executor):
    import rclpy

    observer = rclpy.create_node("lease_observer", context=ros_context)
    executor.add_node(observer)
    child = _child("lease_victim")
    try:
        _wait_up(executor, observer, child, "lease_victim")
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
        killed = time.monotonic()
        assert spin_until(executor, lambda: _on_graph(observer, "lease_victim") == 0, 30.0)
        left_s = time.monotonic() - killed
        assert left_s < LEFT_WITHIN_S, f"the killed node stayed {left_s:.1f} s (the profile's lease is 2 s)"
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


def _fresh_check(ros_context, name: str, wait_s: float = NAME_CHECK_WAIT_S) -> tuple[list[str], float]:
    import rclpy

    other = rclpy.Context()
    rclpy.init(context=other, domain_id=ros_context.get_domain_id())
    try:
        start = time.monotonic()
        return taken_node_names([name], context=other, wait_s=wait_s), time.monotonic() - start
    finally:
        rclpy.try_shutdown(context=other)


def test_the_name_check_returns_once_discovery_is_through_and_refuses_a_live_duplicate(ros_context, executor):
    """A free name: the answer comes well before a generous bound (a fixed wait would take
    it all); a name a node of another process has: found, from a fresh participant each time."""
    import rclpy

    observer = rclpy.create_node("check_observer", context=ros_context)
    executor.add_node(observer)
    child = _child("check_holder")
    try:
        _wait_up(executor, observer, child, "check_holder")
        taken, took_s = _fresh_check(ros_context, "check_nobody", wait_s=30.0)
        assert taken == [] and took_s < 15.0, took_s
        for _ in range(3):
            taken, took_s = _fresh_check(ros_context, "check_holder", wait_s=30.0)
            assert taken == ["/check_holder"], (taken, took_s)
    finally:
        child.kill()
        child.wait()


@pytest.mark.slow
def test_a_sigkilled_controller_restarted_at_once_is_accepted_and_its_dead_writer_goes(ros_context, executor,
                                                                                       processes):
    """Nobody new can discover a dead participant, so the restart passes its name check; the
    dead one's publisher stays on the others' graphs only until its lease runs out."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from hammer_msgs_py.qos import topic_qos

    observer = rclpy.create_node("restart_observer", context=ros_context)
    executor.add_node(observer)
    reports: list[float] = []   # each controller report's stamp (wall clock, s)
    observer.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS, lambda msg: reports.extend(
        msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        for s in msg.status if s.name.split(":", 1)[0] == Nodes.CONTROLLER), topic_qos(Topics.DIAGNOSTICS))
    valve_writers = lambda: [bytes(i.endpoint_gid)
                             for i in observer.get_publishers_info_by_topic(Topics.VALVE_COMMAND)]
    first = processes.ros2_run("hammer_control", "controller")
    assert spin_until(executor, lambda: reports and len(valve_writers()) == 1, UP_WITHIN_S), processes.logs()
    dead = valve_writers()[0]
    killed_wall = time.time()
    first.send_signal(signal.SIGKILL)
    first.wait(timeout=30)
    killed = time.monotonic()
    second = processes.ros2_run("hammer_control", "controller")
    gone_at: list[float] = []   # when the dead one's publisher left the graph, watched throughout

    def dead_gone() -> bool:
        if not gone_at and dead not in valve_writers():
            gone_at.append(time.monotonic())
        return bool(gone_at)

    def new_one_reported() -> bool:
        dead_gone()
        # A controller report stamped after the kill comes from the new one: built, not refused.
        return second.poll() is not None or reports[-1] > killed_wall

    assert spin_until(executor, new_one_reported, UP_WITHIN_S)
    assert second.poll() is None, f"the restarted controller exited with {second.returncode}:\n{processes.logs()}"
    assert spin_until(executor, dead_gone, 30.0)
    gone_s = gone_at[0] - killed
    assert gone_s < LEFT_WITHIN_S, f"the dead controller's publisher stayed {gone_s:.1f} s (lease 2 s)"
    assert spin_until(executor, lambda: len(valve_writers()) == 1 and _on_graph(observer, Nodes.CONTROLLER) == 1,
                      30.0), "the new controller is not alone on the graph"
    assert second.poll() is None


def test_a_reader_that_joins_after_start_up_gets_a_report_at_once_not_a_period_later(
        ros_context, executor, monkeypatch):
    """The report a node sends as it is built reaches no reader that has not matched yet
    (the topic keeps no history): a reader that joins in the watch after start-up makes the
    node report again, so a watcher (the cell, the page, `cellctl status`, the start-up
    bench's observer) hears from it at once, not a report period later."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from hammer_msgs_py import runtime
    from hammer_msgs_py.diagnostics import DiagnosticReport
    from hammer_msgs_py.qos import DIAGNOSTICS_QOS

    monkeypatch.setattr(runtime, "FIRST_REPORT_WATCH_S", 300.0)   # the test's bound, not the watch's
    reporter = rclpy.create_node("report_on_match", context=ros_context)
    executor.add_node(reporter)
    period_s = 600.0   # no periodic report within this test
    runtime.attach_diagnostics(reporter, lambda: [DiagnosticReport("report_on_match")], period_s)
    runtime.publish_first_reports([reporter])      # before anyone listens: reaches nobody
    watcher = rclpy.create_node("report_watcher", context=ros_context)
    executor.add_node(watcher)
    heard = []
    watcher.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS,
                                lambda m: heard.extend(s.name for s in m.status), DIAGNOSTICS_QOS)
    assert spin_until(executor, lambda: "report_on_match" in heard, 120.0)
    for node in (watcher, reporter):
        executor.remove_node(node)
        node.destroy_node()
