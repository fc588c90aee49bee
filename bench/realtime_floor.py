"""What this machine allows a loop of processes with no work in it: the realtime floors.

Three Python processes pass each sample round a ring, as plant, driver and controller do:
the "plant" sends a sample every period, the "driver" and the "controller" forward it, and
the plant times the answer with the same bookkeeping as plant_sim (hammer_plant.latency).
With ``processes=2`` the ring is plant and control stack (driver and controller composed):
the "controller" answers the plant directly.  No work is done per sample.  Two rings:

* ``socket``: UNIX datagram sockets, no ROS: the operating system and the virtual machine
  (scheduling, wake-ups, CPU time taken by the host).
* ``ros``: rclpy nodes on EventsExecutor with the cell's QoS, serialized Float64 messages
  over Fast DDS: the middleware on top of that.

bench_realtime runs both beside the real graph, so the figures of the three layers come from
the same machine in the same minutes.

``python bench/realtime_floor.py {socket,ros} RATE_HZ DURATION_S [CPUS]`` prints the summary
as JSON.
"""
from __future__ import annotations

import json
import selectors
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for _package in ("hammer_msgs_py", "hammer_plant"):  # the latency bookkeeping and the QoS
    sys.path.insert(0, str(ROOT / "src" / _package))
RINGS = {3: ("plant", "driver", "controller"), 2: ("plant", "controller")}


def _realtime(priority: int) -> bool:
    """What a node gets (hammer_msgs_py.runtime): the collector frozen and off, SCHED_FIFO."""
    from hammer_msgs_py.runtime import apply_realtime_priority, quiet_garbage_collector

    quiet_garbage_collector()
    return apply_realtime_priority(priority)


def _socket(directory: Path, role: str) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(directory / role))
    return sock


def _forward(directory: Path, role: str, to: str, stop_after_s: float) -> None:
    sock = _socket(directory, role)
    sock.settimeout(1.0)
    deadline = time.monotonic() + stop_after_s
    while time.monotonic() < deadline:
        try:
            data = sock.recv(64)
        except socket.timeout:
            continue
        try:
            sock.sendto(data, str(directory / to))
        except OSError:  # the next one's queue is full: the sample is lost, as a miss
            pass


def _plant(directory: Path, rate_hz: float, duration_s: float, warmup_s: float,
           first: str = "driver") -> dict:
    from hammer_plant.latency import LatencyMonitor

    period = 1.0 / rate_hz
    monitor = LatencyMonitor(period)
    sock = _socket(directory, "plant")
    sock.setblocking(False)
    selector = selectors.DefaultSelector()
    selector.register(sock, selectors.EVENT_READ)
    time.sleep(0.5)  # the forwarders are bound
    start = time.monotonic()
    measure_from = start + warmup_s
    k = 0
    while True:
        now = time.monotonic()
        if now - start >= duration_s:
            break
        due = start + k * period
        if now >= due:
            # As plant_sim does: a late tick sends the newest sample only.
            k = int((now - start) / period) + 1
            if now >= measure_from:
                monitor.sample_published(time.perf_counter())
            try:
                sock.sendto(b"s", str(directory / first))
            except OSError:  # the driver's queue is full (it was descheduled): a lost sample
                pass
            continue
        for _key, _events in selector.select(timeout=due - now):
            while True:
                try:
                    sock.recv(64)
                except BlockingIOError:
                    break
                monitor.command_received(time.perf_counter())
    return monitor.summary().as_dict()


# role: (publishes, subscribes), per ring size
_RING_TOPICS = {3: {"plant": ("floor_sample", "floor_answer"), "driver": ("floor_state", "floor_sample"),
                    "controller": ("floor_answer", "floor_state")},
                2: {"plant": ("floor_sample", "floor_answer"), "controller": ("floor_answer", "floor_sample")}}


def _next_role(role: str, processes: int) -> str:
    ring = RINGS[processes]
    return ring[(ring.index(role) + 1) % len(ring)]


def _ros_role(role: str, rate_hz: float, duration_s: float, warmup_s: float, realtime,
              processes: int = 3) -> dict | None:
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64

    from hammer_msgs_py.qos import SAMPLE_QOS
    from hammer_plant.latency import LatencyMonitor

    rclpy.init()
    node = Node(f"floor_{role}")
    executor = EventsExecutor()
    executor.add_node(node)
    out_topic, in_topic = _RING_TOPICS[processes][role]
    pub = node.create_publisher(Float64, out_topic, SAMPLE_QOS)
    monitor = LatencyMonitor(1.0 / rate_hz)
    if role == "plant":
        sample = serialize_message(Float64())
        node.create_subscription(Float64, in_topic, lambda _raw: monitor.command_received(time.perf_counter()),
                                 SAMPLE_QOS, raw=True)
        measure_from = time.monotonic() + warmup_s

        def tick():
            if time.monotonic() >= measure_from:
                monitor.sample_published(time.perf_counter())
            pub.publish(sample)

        node.create_timer(1.0 / rate_hz, tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
    else:
        node.create_subscription(Float64, in_topic, pub.publish, SAMPLE_QOS, raw=True)
    realtime()
    end = time.monotonic() + (duration_s if role == "plant" else duration_s + 30.0)
    from rclpy.executors import ExternalShutdownException

    try:
        while time.monotonic() < end and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (ExternalShutdownException, KeyboardInterrupt):  # terminated by measure()
        pass
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return monitor.summary().as_dict() if role == "plant" else None


def measure(rate_hz: float, duration_s: float, warmup_s: float = 3.0, priority: int = 50,
            cpus: str = "", transport: str = "socket", env: dict | None = None,
            processes: int = 3) -> dict:
    """Run the ring for ``duration_s`` (the first ``warmup_s`` not counted) under SCHED_FIFO
    at ``priority``, on the CPUs ``cpus`` ("1", "0,1"; "" = anywhere); the summary.
    ``transport`` is "socket" or "ros" (``env``: the processes' environment, for ROS);
    ``processes`` 3 (plant, driver, controller) or 2 (plant, control stack)."""
    if transport not in ("socket", "ros"):
        raise ValueError(f"transport {transport!r}: expected 'socket' or 'ros'")
    if processes not in RINGS:
        raise ValueError(f"processes={processes}: expected one of {sorted(RINGS)}")
    if not duration_s > warmup_s >= 0.0:
        raise ValueError(f"duration_s={duration_s} must exceed warmup_s={warmup_s} (>= 0)")
    from procs import stop_all

    with tempfile.TemporaryDirectory() as tmp:
        procs = [subprocess.Popen([sys.executable, __file__, "--role", role, tmp, str(rate_hz),
                                   str(duration_s), str(warmup_s), str(priority), cpus or "-",
                                   transport, str(processes)],
                                  env=env,
                                  stdout=subprocess.PIPE, text=True) for role in reversed(RINGS[processes])]
        procs.reverse()  # the forwarders start first, the plant last
        try:
            out, _ = procs[0].communicate(timeout=duration_s + 60)
        finally:
            stop_all(procs, timeout_s=10.0)
    result = json.loads(out)
    result["rate_hz"] = rate_hz
    result["duration_s"] = duration_s
    result["transport"] = transport
    result["processes"] = processes
    return result


def _main(argv: list[str]) -> int:
    if argv and argv[0] == "--role":
        role, directory, rate, duration, warmup, priority, cpus, transport, processes = argv[1:10]
        processes = int(processes)
        from hammer_msgs_py.runtime import apply_cpu_affinity

        apply_cpu_affinity("" if cpus == "-" else cpus)  # before rclpy: its threads inherit it
        if transport == "ros":
            fifo = []
            summary = _ros_role(role, float(rate), float(duration), float(warmup),
                                lambda: fifo.append(_realtime(int(priority))), processes)
            if summary is not None:
                summary["under_sched_fifo"] = bool(fifo and fifo[0])
                print(json.dumps(summary))
            return 0
        fifo = _realtime(int(priority))
        directory = Path(directory)
        if role == "plant":
            summary = _plant(directory, float(rate), float(duration), float(warmup),
                             first=_next_role("plant", processes))
            summary["under_sched_fifo"] = fifo
            print(json.dumps(summary))
        else:
            _forward(directory, role, _next_role(role, processes), float(duration) + 30.0)
        return 0
    if len(argv) not in (3, 4) or argv[0] not in ("socket", "ros"):
        print(__doc__)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    print(json.dumps(measure(float(argv[1]), float(argv[2]), cpus=argv[3] if len(argv) == 4 else "",
                             transport=argv[0]), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
