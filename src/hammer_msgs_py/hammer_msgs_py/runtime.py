"""How every node of the cell is started: --help, ROS arguments, executor, clean shutdown.

rclpy and the ROS message packages are imported inside the functions that use them (marked
"lazy: ROS"), so that this module, its settings and checks, loads without ROS.

Importing it points Fast DDS at the project's participant profile (:func:`apply_fastdds_profile`),
so every process of the project, and every child it starts, discovers and forgets nodes on
the same short lease.
"""
from __future__ import annotations

import argparse
import contextlib
import fcntl
import functools
import gc
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import xml.etree.ElementTree as ElementTree
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import IO, TYPE_CHECKING, Any, Callable, Iterable, Iterator, MutableMapping, Sequence, TypeVar

from hammer_msgs_py.diagnostics import DiagnosticReport, to_array
from hammer_msgs_py.errors import ContractError
from hammer_msgs_py.names import Topics

if TYPE_CHECKING:  # annotations only: the module loads without ROS
    from rclpy.clock import Clock
    from rclpy.context import Context
    from rclpy.executors import Executor
    from rclpy.node import Node

NodeT = TypeVar("NodeT", bound="Node")

ROS_ARGS_EPILOG = (
    "ROS arguments follow --ros-args, e.g. --ros-args -p name:=value, "
    "--params-file FILE, -r __node:=NAME, -p use_sim_time:=true.  "
    "Environment: HAMMER_RT_PRIORITY=N runs the node under SCHED_FIFO at priority N (0: "
    "normal scheduling; the control path's default is 50 where permitted), its other "
    "threads (the middleware's) just below unless HAMMER_RT_THREADS=main; "
    "HAMMER_CPU_AFFINITY=1 keeps it on CPU 1 (put a loop's nodes on one core); "
    "HAMMER_EXECUTOR=single selects SingleThreadedExecutor.")

# Executor kinds: "events" (rclpy.experimental.EventsExecutor) or "single"
# (SingleThreadedExecutor).  EventsExecutor is several times faster and has the shorter
# latency tail; nodes drive it with spin_once() in a loop, since its spin() has been seen to
# busy-loop (docs/ARCHITECTURE.md).  HAMMER_EXECUTOR=single selects the fallback.
EXECUTOR_ENV = "HAMMER_EXECUTOR"
DEFAULT_EXECUTOR = "events"
# HAMMER_RT_PRIORITY=N (1-99) runs a node under SCHED_FIFO at priority N, where permitted.
RT_PRIORITY_ENV = "HAMMER_RT_PRIORITY"
# HAMMER_RT_THREADS=main puts only the main thread under SCHED_FIFO, the other threads
# keeping the normal policy (the default, "all", puts them just below it: see
# MIDDLEWARE_RT_PRIORITY_BELOW_MAIN); for a process whose other threads must not run at
# realtime priority, and to measure the difference (bench/bench_cli_load.py).
RT_THREADS_ENV = "HAMMER_RT_THREADS"
RT_THREADS_CHOICES = ("all", "main")
# HAMMER_CPU_AFFINITY=1 (or 2,3) keeps a node and all its threads on those CPUs.  The nodes
# of one loop on one core answer faster than spread over two: a wake-up on the other core
# costs an inter-processor interrupt, dear on a virtual machine (docs/ARCHITECTURE.md).
CPU_AFFINITY_ENV = "HAMMER_CPU_AFFINITY"


def make_executor(context: Context | None = None, kind: str | None = None) -> Executor:
    """An executor of the requested kind on ``context``, falling back to single-threaded."""
    import rclpy.executors  # lazy: ROS

    kind = kind or os.environ.get(EXECUTOR_ENV, DEFAULT_EXECUTOR)
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor  # optional: not in every rclpy
            return EventsExecutor(context=context)
        except (ImportError, AttributeError):
            pass
    elif kind != "single":
        raise ValueError(f"unknown executor kind {kind!r}; expected 'events' or 'single'")
    return rclpy.executors.SingleThreadedExecutor(context=context)


# The control path (plant_sim in realtime, sensor_driver, controller, `cell --realtime`) asks
# for SCHED_FIFO at this priority by default, where the machine allows it, as ros2_control's
# controller manager does: on a shared machine a normal-priority loop waits behind whatever
# else runs, and a wait of five samples trips the controller's watchdog.
CONTROL_PATH_RT_PRIORITY = 50


def realtime_priority_setting(default: int = 0) -> int:
    """$HAMMER_RT_PRIORITY (0 = normal scheduling), or ``default`` when unset; ValueError
    with the reason when it is not a whole number in 0-99 (or $HAMMER_RT_THREADS is not one
    of RT_THREADS_CHOICES: both are refused wherever a node reads its priority)."""
    realtime_threads_setting()
    text = os.environ.get(RT_PRIORITY_ENV, "")
    if not text.strip():
        return default
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 99:
        raise ValueError(f"{RT_PRIORITY_ENV}={text!r}: expected a whole number 0-99 (0 = normal scheduling)")
    return value


def realtime_threads_setting() -> str:
    """$HAMMER_RT_THREADS, "all" when unset; ValueError with the reason if not a choice."""
    text = os.environ.get(RT_THREADS_ENV, "").strip() or RT_THREADS_CHOICES[0]
    if text not in RT_THREADS_CHOICES:
        raise ValueError(f"{RT_THREADS_ENV}={text!r}: expected one of {', '.join(RT_THREADS_CHOICES)}")
    return text


def apply_realtime_priority(priority: int | None = None) -> bool:
    """Run this process under SCHED_FIFO (``priority`` or $HAMMER_RT_PRIORITY); False if not allowed.

    Applies to the calling thread only (threads started later inherit it).
    """
    if priority is None:
        priority = realtime_priority_setting()
    if priority <= 0:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(priority, 99)))
    except (AttributeError, PermissionError, OSError):
        return False
    return True


# Under SCHED_FIFO the process's other threads (Fast DDS's receive and event threads, rmw's
# graph listener, made at rclpy init) run this much below its main thread: above every
# normal-priority process, so the loop's samples and states do not wait behind a `ros2`
# command starting up beside the cell (docs/DEPLOYMENT.md, "The control box beside a
# person's command line"), and below the main thread, so that discovering such a command
# inside this process never runs ahead of the loop's own callbacks.
MIDDLEWARE_RT_PRIORITY_BELOW_MAIN = 1


def apply_realtime_priority_to_process(priority: int) -> bool:
    """SCHED_FIFO for every thread of this process: the calling thread at ``priority``, the
    others (threads started so far) MIDDLEWARE_RT_PRIORITY_BELOW_MAIN below it; False (and
    nothing changed) if not allowed or ``priority`` is 0.  Threads started later inherit
    their starter's."""
    if not apply_realtime_priority(priority):
        return False
    others = max(1, min(priority, 99) - MIDDLEWARE_RT_PRIORITY_BELOW_MAIN)
    caller = threading.get_native_id()
    for tid in process_thread_ids():
        if tid != caller:
            with contextlib.suppress(OSError):   # it ended meanwhile
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(others))
    return True


def process_thread_ids() -> list[int]:
    """The kernel thread ids of this process (Linux /proc; only the caller's elsewhere)."""
    try:
        return [int(entry) for entry in os.listdir("/proc/self/task")]
    except OSError:
        return [threading.get_native_id()]


def parse_cpu_list(text: str) -> set[int]:
    """``"1"`` or ``"0,2"`` as a set of CPU numbers; ValueError with the reason otherwise."""
    try:
        cpus = {int(part) for part in text.split(",") if part.strip()}
    except ValueError:
        raise ValueError(f"{CPU_AFFINITY_ENV}={text!r}: expected CPU numbers such as 1 or 0,2") from None
    available = os.sched_getaffinity(0)
    if not cpus or not cpus <= available:
        raise ValueError(f"{CPU_AFFINITY_ENV}={text!r}: CPUs must be among {sorted(available)}")
    return cpus


def apply_cpu_affinity(text: str | None = None) -> set[int] | None:
    """Pin this process to the CPUs of ``text`` (or $HAMMER_CPU_AFFINITY); None if unset.

    Call it before rclpy starts, so that the middleware's threads inherit it.
    """
    text = os.environ.get(CPU_AFFINITY_ENV, "") if text is None else text
    if not text.strip():
        return None
    cpus = parse_cpu_list(text)
    os.sched_setaffinity(0, cpus)
    return cpus


def quiet_garbage_collector() -> None:
    """Keep the cyclic garbage collector out of the control loop.

    Objects made during start-up are frozen out of collection, and automatic collection is
    off: a full collection is a known source of latency outliers in a Python loop.  The
    nodes' steady state allocates no reference cycles, so memory stays flat (a realtime
    process may call gc.collect() itself at a quiet moment).
    """
    freeze_start_up_objects()
    gc.disable()


def enter_realtime(priority: int) -> bool:
    """After start-up: SCHED_FIFO at ``priority`` (0: none) for the calling thread and just
    below it for the process's other threads (:func:`apply_realtime_priority_to_process`;
    the calling thread only with $HAMMER_RT_THREADS=main), with the collector quiet, where
    permitted; otherwise only the start-up objects frozen.  True if SCHED_FIFO was taken."""
    every_thread = realtime_threads_setting() == "all"
    if (apply_realtime_priority_to_process(priority) if every_thread
            else apply_realtime_priority(priority)):
        quiet_garbage_collector()
        return True
    freeze_start_up_objects()
    return False


def freeze_start_up_objects() -> None:
    """Move everything made during start-up out of the collector's reach, collection still on.

    A full collection walks every tracked object; after start-up that is rclpy, NumPy and
    the node's own tables, a few hundred thousand objects and tens of milliseconds, in the
    middle of a sample period.  Frozen, a collection walks only what was made since.
    """
    gc.collect()
    gc.freeze()


@contextmanager
def paused_garbage_collector() -> Iterator[None]:
    """No automatic cyclic collection inside the block (a lockstep run), restored after."""
    was_enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


# How far a sample's stamp may run ahead of a simulated clock and still count as the time:
# the plant publishes /clock at least every this often (clock_every_n_samples is bounded
# to match), so a stamp further ahead is wrong, not early.
MAX_STAMP_LEAD_S = 0.5


def sample_now_s(clock: Clock, stamp_s: float | None = None) -> float:
    """A node's time, in seconds, on receiving a sample stamped ``stamp_s``.

    On simulated time the plant may publish /clock only every n-th sample
    (``clock_every_n_samples``); the sample's stamp is a reading of the same clock, finer, so
    the later of the two is the time, as long as the stamp is at most ``MAX_STAMP_LEAD_S``
    ahead (a stamp far in the future must not hold a watchdog off).  On wall time the clock
    alone is the time: a stamp from another machine's clock must not move it.
    """
    # The clock's handle directly: Clock.now() builds a Time object per call, a measurable
    # part of a lockstep sample (two calls a sample on the control path).
    handle = clock.handle
    with handle:
        now_s = handle.get_now().nanoseconds * 1e-9
        if (stamp_s is not None and now_s < stamp_s <= now_s + MAX_STAMP_LEAD_S
                and handle.get_ros_time_override_is_enabled()):
            return stamp_s
    return now_s


class StopRequest:
    """SIGINT and SIGTERM as a flag that the spin loop reads between callbacks.

    rclpy's own handler ends in a KeyboardInterrupt raised wherever the main thread happens
    to be; inside a callback that the executor's C++ code called, that aborted the process
    ("terminate called after throwing pybind11::error_already_set"), losing whatever
    ``close()`` would have written.  Start rclpy with :func:`init_ros` to use this instead.
    """

    def __init__(self) -> None:
        self.signal: int | None = None

    @property
    def requested(self) -> bool:
        return self.signal is not None

    def install(self) -> "StopRequest":
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        return self

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        self.signal = signum
        # A second signal ends the process at once (a node stuck in close(), say).
        signal.signal(signum, signal.SIG_DFL)


# The project's Fast DDS participant profile (docs/DEPLOYMENT.md, "Discovery's timing"): a
# 2 s lease, so that a killed node leaves every graph within 2 s instead of Fast DDS's 20 s,
# and an announcement every 0.25 s, which bounds how long a new participant waits to hear
# from every running one (the start-up name check waits that long). Jazzy's Fast DDS (2.14)
# reads the file this variable names once per process, when the first participant is made;
# unset, it reads DEFAULT_FASTRTPS_PROFILES.xml from the working directory if there is one.
FASTDDS_PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
FASTDDS_WORKING_DIR_PROFILE = "DEFAULT_FASTRTPS_PROFILES.xml"
FASTDDS_PROFILE = Path(__file__).with_name("fastdds_profile.xml")
# For ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: rmw_fastrtps replaces a profile's transports
# for that range (shared memory and UDPv4), and the shared-memory transport stalls the loop
# when someone's command line joins (docs/DEPLOYMENT.md), so such a process is started with
# this profile, which sets up what rmw would for LOCALHOST over UDPv4 alone, and the range
# SYSTEM_DEFAULT, which leaves a profile as it is.
FASTDDS_PROFILE_LOCALHOST = Path(__file__).with_name("fastdds_profile_localhost.xml")
DISCOVERY_RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
STATIC_PEERS_ENV = "ROS_STATIC_PEERS"
FASTDDS_DEFAULT_ANNOUNCEMENT_S = 3.0   # Fast DDS's own, for a profile that sets none
FASTDDS_DEFAULT_LEASE_S = 20.0


def fastdds_profile_in_effect(environ: MutableMapping[str, str] | None = None) -> Path | None:
    """The profile file Fast DDS will read in this environment: the one the variable names
    (when not empty), else a DEFAULT_FASTRTPS_PROFILES.xml in the working directory; None
    for none (Fast DDS's defaults)."""
    environ = os.environ if environ is None else environ
    named = environ.get(FASTDDS_PROFILE_ENV, "").strip()
    if named:
        return Path(named)
    if os.path.isfile(FASTDDS_WORKING_DIR_PROFILE):
        return Path(FASTDDS_WORKING_DIR_PROFILE).resolve()
    return None


def is_project_profile(path: Path) -> bool:
    """Whether ``path`` is one of the project's profiles (this copy's, or another install's
    or checkout's: a child process may run from another tree than its parent)."""
    return path.name in (FASTDDS_PROFILE.name, FASTDDS_PROFILE_LOCALHOST.name) \
        and path.parent.name == FASTDDS_PROFILE.parent.name


def apply_fastdds_profile(environ: MutableMapping[str, str] | None = None) -> Path:
    """Name the project's profile in FASTRTPS_DEFAULT_PROFILES_FILE unless the user chose a
    profile of their own (:func:`fastdds_profile_in_effect`): the user's choice wins, range
    and all. For ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST the profile is the localhost one and
    the range becomes SYSTEM_DEFAULT (see FASTDDS_PROFILE_LOCALHOST); a process started with
    those two (a child of one) keeps them. Returns the file Fast DDS will read."""
    environ = os.environ if environ is None else environ
    chosen = fastdds_profile_in_effect(environ)
    if chosen is not None and not is_project_profile(chosen):
        return chosen
    discovery_range = environ.get(DISCOVERY_RANGE_ENV, "").strip().upper()
    already_localhost = chosen is not None and chosen.name == FASTDDS_PROFILE_LOCALHOST.name
    # OFF (a graph within one process) keeps the profile chosen before: Fast DDS reads one
    # file per process, at its first participant, whatever the later ones are given.
    # With static peers (other hosts, by unicast) LOCALHOST is left to rmw: the localhost
    # profile reaches nothing beyond the loopback.
    static_peers = bool(environ.get(STATIC_PEERS_ENV, "").strip())
    localhost = (discovery_range == "LOCALHOST" and not static_peers) or (
        discovery_range in ("SYSTEM_DEFAULT", "OFF") and already_localhost)
    profile = FASTDDS_PROFILE_LOCALHOST if localhost else FASTDDS_PROFILE
    if localhost and discovery_range == "LOCALHOST":
        environ[DISCOVERY_RANGE_ENV] = "SYSTEM_DEFAULT"
    environ[FASTDDS_PROFILE_ENV] = str(profile)
    return profile


# At import: every process of the project imports this module before it starts rclpy
# (whichever call starts it), so the profile is in its environment, and in its children's.
apply_fastdds_profile()


def announcement_period_s(profile: Path | None) -> float:
    """How often a participant made with ``profile`` announces itself (s): see
    :func:`discovery_duration_s`."""
    return discovery_duration_s(profile, "leaseAnnouncement", FASTDDS_DEFAULT_ANNOUNCEMENT_S)


def lease_duration_s(profile: Path | None) -> float:
    """How long after its last announcement a participant made with ``profile`` is taken
    for gone (s): see :func:`discovery_duration_s`."""
    return discovery_duration_s(profile, "leaseDuration", FASTDDS_DEFAULT_LEASE_S)


def discovery_duration_s(profile: Path | None, tag: str, default_s: float) -> float:
    """The ``tag`` duration of the default participant profile's discovery settings in
    ``profile`` (s); ``default_s`` (Fast DDS's own) if it sets none or the file cannot be read
    (Fast DDS then uses its defaults too), inf if the value is not a number."""
    if profile is None:
        return default_s
    try:
        root = ElementTree.parse(profile).getroot()
    except (OSError, ElementTree.ParseError):
        return default_s
    for participant in _xml_elements(root, "participant"):
        if participant.get("is_default_profile", "").strip().lower() != "true":
            continue
        for duration in _xml_elements(participant, tag):
            try:
                return sum(float(child.text or 0) * (1e-9 if _xml_tag(child) == "nanosec" else 1.0)
                           for child in duration if _xml_tag(child) in ("sec", "nanosec"))
            except ValueError:   # DURATION_INFINITY and the like
                return math.inf
    return default_s


def _xml_tag(element: ElementTree.Element) -> str:
    return element.tag.rsplit("}", 1)[-1]   # without the XML namespace


def _xml_elements(root: ElementTree.Element, tag: str) -> list[ElementTree.Element]:
    return [e for e in root.iter() if _xml_tag(e) == tag]


def init_context(args: list[str] | None = None, **kwargs: Any) -> None:
    """``rclpy.init(args, **kwargs)``; ROS arguments rcl cannot use (a --params-file that is
    not valid YAML, a malformed -p) are refused as a ContractError with rcl's reason."""
    # lazy: ROS
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation

    apply_fastdds_profile()   # again: the environment may have changed since the import
    try:
        rclpy.init(args=args, **kwargs)
    except rclpy_implementation.RCLError as err:
        raise _refused_ros_args(args, err) from None



@contextlib.contextmanager
def private_context(args: list[str] | None = None, domain_id: int | None = None) -> Iterator[Context]:
    """An rclpy Context whose participant discovers nothing outside this process, started
    with ``args`` as a node's command line (ContractError for ROS arguments rcl refuses).
    For graphs that live in one process (the lockstep cell, the fuzzer): no other cell on
    the machine, on whatever domain, can join them or be disturbed by them.  rcl reads the
    discovery range at init, so the environment is changed for that call only."""
    import rclpy  # lazy: ROS

    previous = os.environ.get(DISCOVERY_RANGE_ENV)
    os.environ[DISCOVERY_RANGE_ENV] = "OFF"
    context = rclpy.Context()
    try:
        try:
            init_context(args, context=context, domain_id=domain_id if domain_id is not None
                         else int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
        finally:
            if previous is None:
                os.environ.pop(DISCOVERY_RANGE_ENV, None)
            else:
                os.environ[DISCOVERY_RANGE_ENV] = previous
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def _refused_ros_args(argv: Sequence[str] | None, err: Exception) -> ContractError:
    """rcl's refusal of ROS arguments as a one-line ContractError naming them."""
    given = [str(a) for a in (argv or [])]
    ros_args = given[given.index("--ros-args"):] if "--ros-args" in given else given
    return ContractError("--ros-args", " ".join(ros_args), " ".join(str(err).split()))


def init_ros(args: list[str] | None = None, **kwargs: Any) -> StopRequest:
    """``rclpy.init`` without rclpy's signal handlers; SIGINT/SIGTERM set the returned flag."""
    from rclpy.signals import SignalHandlerOptions  # lazy: ROS

    init_context(args, signal_handler_options=SignalHandlerOptions.NO, **kwargs)
    return StopRequest().install()


def spin_until_shutdown(executor: Executor, context: Context | None = None, step_s: float = 0.1,
                        stop: StopRequest | None = None) -> None:
    """Spin with spin_once() until the context shuts down or ``stop`` is requested (at most
    ``step_s`` after the signal)."""
    import rclpy  # lazy: ROS

    while rclpy.ok(context=context) and not (stop is not None and stop.requested):
        executor.spin_once(timeout_sec=step_s)


def spin_until(executor: Executor, predicate: Callable[[], bool], timeout_s: float,
               step_s: float = 0.05) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout_s`` of wall time passes."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() >= deadline:
            return bool(predicate())
        executor.spin_once(timeout_sec=step_s)
    return True


def stop_processes(procs: Sequence[subprocess.Popen[Any]], timeout_s: float = 15.0,
                   sig: int | None = None) -> None:
    """End child processes whatever state they are in: ``sig`` (SIGTERM by default) to every
    one still running, in order, then up to ``timeout_s`` each to exit, then SIGKILL."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM if sig is None else sig)
    for proc in procs:
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def close_node(node: Node) -> None:
    """The node's own ``close()`` if it has one (bags, timers), then destroy it, even if close fails."""
    close = getattr(node, "close", None)
    try:
        if close is not None:
            close()
    finally:
        node.destroy_node()


def close_nodes(executor: Executor, nodes: Iterable[Node]) -> None:
    """Take ``nodes`` off ``executor`` and close each (see :func:`close_node`)."""
    for node in list(nodes):
        executor.remove_node(node)
        close_node(node)


def split_ros_args(argv: Sequence[str]) -> list[str]:
    """The user arguments of ``argv`` (program name dropped, ROS arguments removed);
    ContractError if rcl cannot use the ROS arguments (a --params-file it cannot parse)."""
    # lazy: ROS
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.utilities import remove_ros_args

    try:
        return remove_ros_args(list(argv))[1:]
    except rclpy_implementation.RCLError as err:
        raise _refused_ros_args(argv, err) from None


def parse_args(prog: str, description: str, argv: Sequence[str] | None,
               add_arguments: Callable[[argparse.ArgumentParser], None] | None = None
               ) -> tuple[argparse.Namespace, list[str]]:
    argv = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(prog=prog, description=description, epilog=ROS_ARGS_EPILOG)
    if add_arguments is not None:
        add_arguments(parser)
    try:
        user_args = split_ros_args(argv)
    except ContractError as err:
        parser.error(f"refused arguments: {err}")  # exit code 2, as for any bad argument
    return parser.parse_args(user_args), argv


# Start-up check for a node name already on the graph. A running participant answers a new
# one at its next announcement, not at once (measured: with a 30 s announcement period a
# newcomer heard from none of seven running participants within 6 s), so one announcement
# period of the profile in effect after the probe's participant is made, and a margin
# (name_check_window_s), every running participant has been heard from. Its node names then
# come with endpoint discovery. So the check looks until all of these hold:
# - the window has passed, counted in time this process ran: each turn of its loop counts at
#   most NAME_CHECK_TURN_MAX_S, so on a machine loaded enough to hold the process back, where
#   discovery's own work is late as well, the window stretches with it;
# - no participant it knows is still without node names (its discovery-info writer on the
#   graph, none of its nodes yet), for at most NODE_NAMES_WAIT_S each (one with no node);
# - no participant has newly appeared for NAME_CHECK_SETTLE_S (discovery still going on).
# NAME_CHECK_WAIT_S bounds it all. A name taken later than that (a participant starved of CPU,
# or one with a profile announcing less often) is still caught at run time as a second writer
# (hammer_msgs_py.writers).
NAME_CHECK_WAIT_S = 4.0
# Beyond the announcement period, for the answer's way and its processing: a running node was
# seen up to 0.28 s after its period (0.25 s) under a load average of 16 on two cores.
NAME_CHECK_MARGIN_S = 0.35
NAME_CHECK_TURN_S = 0.02
NAME_CHECK_TURN_MAX_S = 0.04
NAME_CHECK_SETTLE_S = 0.3
NODE_NAMES_WAIT_S = 0.5
DISCOVERY_INFO_TOPIC = "ros_discovery_info"   # rmw_dds_common's, one writer per participant
# Every rclpy (and rclcpp) node publishes on these: an endpoint of a participant under a node
# name shows that its node names have arrived.
NODE_ENDPOINT_TOPICS = ("/parameter_events", "/rosout")
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"      # rmw_dds_common's name for an endpoint's node not yet known


def name_check_window_s(profile: Path | None = None) -> float:
    """How long after its participant is made a probe must look before an empty answer
    means no node of the name runs: one announcement period of ``profile`` (the one in
    effect by default) and NAME_CHECK_MARGIN_S; inf when the period is not known."""
    return announcement_period_s(fastdds_profile_in_effect() if profile is None else profile) + NAME_CHECK_MARGIN_S


def _participant(gid: Sequence[int]) -> bytes:
    return bytes(gid[:12])   # an endpoint's gid begins with its participant's GUID prefix


def discovered_participants(probe: Node) -> tuple[set[bytes], set[bytes]]:
    """The participants (GUID prefixes) on ``probe``'s graph, its own included (each one's
    discovery-info writer is known), and those of them whose node names have not arrived
    (none of their endpoints is under a node yet)."""
    participants = {_participant(e.endpoint_gid)
                    for e in probe.get_publishers_info_by_topic(DISCOVERY_INFO_TOPIC, no_mangle=True)}
    named = {_participant(e.endpoint_gid) for topic in NODE_ENDPOINT_TOPICS
             for e in probe.get_publishers_info_by_topic(topic) if e.node_name != UNKNOWN_NODE_NAME}
    return participants, participants - named


def taken_node_names(names: Sequence[str], context: Context | None = None, wait_s: float = NAME_CHECK_WAIT_S,
                     stop: "StopRequest | None" = None) -> list[str]:
    """Which of ``names`` (in the namespace this process's arguments give) another node of
    the graph already has, looked up before this process creates them.

    A probe node named ``names[0]`` is created, so the process's remapping (``-r
    __node:=NAME``, ``-r __ns:=NS``) applies to it as to the node it stands for; its own name
    then counts once. It looks until discovery is through (see NAME_CHECK_WAIT_S), at most
    ``wait_s``, less when a name is found or ``stop`` is requested, and is destroyed before
    returning.
    """
    import rclpy  # lazy: ROS

    window_s = name_check_window_s()
    probe = rclpy.create_node(names[0], context=context, start_parameter_services=False)
    try:
        namespace = probe.get_namespace()
        wanted = [(probe.get_name(), namespace)] + [(n, namespace) for n in names[1:]]
        start = last = newest = time.monotonic()
        ran_s = 0.0                           # the window's time: each turn counts at most NAME_CHECK_TURN_MAX_S
        known: set[bytes] = set()
        first_unnamed: dict[bytes, float] = {}   # participant -> when it was first seen without node names
        while True:
            graph = probe.get_node_names_and_namespaces()
            taken = [f"{ns.rstrip('/')}/{n}" for i, (n, ns) in enumerate(wanted)
                     if graph.count((n, ns)) > (1 if i == 0 else 0)]
            if taken:
                return taken
            now = time.monotonic()
            if now - start >= wait_s or (stop is not None and stop.requested):
                return []
            ran_s += min(now - last, NAME_CHECK_TURN_MAX_S)
            last = now
            participants, unnamed = discovered_participants(probe)
            if participants - known:
                known |= participants
                newest = now
            for participant in unnamed:
                first_unnamed.setdefault(participant, now)
            waiting = [p for p in unnamed if now - first_unnamed[p] < NODE_NAMES_WAIT_S]
            if ran_s >= window_s and not waiting and now - newest >= NAME_CHECK_SETTLE_S:
                return []
            time.sleep(NAME_CHECK_TURN_S)
    finally:
        probe.destroy_node()


FREE_DOMAIN_RANGE = range(10, 100)
_claimed_domain_locks: list[IO[str]] = []


def claim_free_domain(domains: range = FREE_DOMAIN_RANGE) -> int:
    """A ROS domain no other claimant on this machine holds, held until the process exits.

    For runs that must not meet anyone's cell (the test suite, the fault campaign, which
    kills nodes and injects second writers): each holds an exclusive lock on a file in the
    temp directory, so two such runs never share a domain.  RuntimeError if all are taken.
    """
    for domain in domains:
        path = os.path.join(tempfile.gettempdir(), f"hammer_ros_domain_{domain}.lock")
        handle = open(path, "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _claimed_domain_locks.append(handle)
        return domain
    raise RuntimeError(f"no free ROS domain in {domains.start}-{domains.stop - 1}")


def name_taken_message(prog: str, taken: Sequence[str]) -> str:
    domain = os.environ.get("ROS_DOMAIN_ID", "0")
    return (f"{prog}: refused: a node named {', '.join(taken)} is already running on ROS domain "
            f"{domain}; one writer per actuator: stop that one first (under another name, with "
            "-r __node:=NAME, a second writer is still detected and the cell held in its safe state)")


def run_node(make_node: Callable[[argparse.Namespace], Node | list[Node] | tuple[Node, ...]], *,
             prog: str, description: str,
             argv: Sequence[str] | None = None,
             add_arguments: Callable[[argparse.ArgumentParser], None] | None = None,
             executor_kind: str | None = None,
             control_path: Callable[[Node], bool] | None = None,
             unique_name: str | Sequence[str] | None = None,
             spin: Callable[[list[Node], Executor, StopRequest], None] | None = None) -> int:
    """Parse arguments, start rclpy, spin the node until SIGINT/SIGTERM, shut down cleanly.

    ``make_node(args)`` builds the node (or a list of nodes, composed on one executor) after
    rclpy is initialised.  A node may define
    ``close()``; it is called on the way out whatever ended the spin.  Bad start-up
    parameters (ContractError) end the process with exit code 2 and a one-line reason.
    ``control_path(node)`` true: the node asks for SCHED_FIFO at CONTROL_PATH_RT_PRIORITY
    unless $HAMMER_RT_PRIORITY says otherwise.  ``unique_name``: the node's default name (or
    the names of the nodes composed); if a node of that name (after remapping) is already on
    the graph, the process ends before creating its node, with exit code 3 and the reason.
    ``spin(nodes, executor, stop)``, when given, runs the process's loop instead of
    :func:`spin_until_shutdown` (an I/O link's loop that serves the executor between
    samples); it returns once rclpy shuts down or ``stop`` is requested.
    """
    args, argv = parse_args(prog, description, argv, add_arguments)
    try:
        apply_cpu_affinity()
        realtime_priority_setting()  # a bad value is refused before anything starts
    except ValueError as err:
        print(f"{prog}: {err}", file=sys.stderr)
        return 2
    # lazy: ROS
    import rclpy
    from rclpy.executors import ExternalShutdownException

    try:
        stop = init_ros(argv)
    except ContractError as err:
        print(f"{prog}: refused arguments: {err}", file=sys.stderr)
        return 2
    nodes: list[Node] = []
    code = 0
    try:
        if unique_name is not None:
            names = [unique_name] if isinstance(unique_name, str) else list(unique_name)
            taken = taken_node_names(names, stop=stop)
            if taken:
                print(name_taken_message(prog, taken), file=sys.stderr)
                return 3
            if stop.requested:   # a signal during the check: never start
                return 0
        try:
            made = make_node(args)
        except ContractError as err:
            print(f"{prog}: refused parameter: {err}", file=sys.stderr)
            return 2
        nodes = list(made) if isinstance(made, (list, tuple)) else [made]
        executor = make_executor(kind=executor_kind)
        for node in nodes:
            executor.add_node(node)
        publish_first_reports(nodes)
        # After start-up, so that the start-up itself (imports, discovery) does not hold a
        # core under SCHED_FIFO; the middleware's threads too (enter_realtime).
        default = CONTROL_PATH_RT_PRIORITY if control_path is not None and control_path(nodes[0]) else 0
        priority = realtime_priority_setting(default)
        if not enter_realtime(priority) and priority > 0:
            nodes[0].get_logger().warning(f"SCHED_FIFO priority {priority} not permitted here: "
                                          "normal scheduling (run as root or with CAP_SYS_NICE)")
        if spin is None:
            spin_until_shutdown(executor, stop=stop)
        else:
            spin(nodes, executor, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in reversed(nodes):
            close_node(node)
        rclpy.try_shutdown()
    return code


def attach_diagnostics(node: Node, reports_fn: Callable[[], Iterable[DiagnosticReport]],
                       period_s: float = 1.0) -> Callable[[], None]:
    """Publish ``reports_fn()`` (DiagnosticReport list) on /diagnostics every ``period_s``.

    Returns a function that publishes immediately, for a node that wants to report a change
    of level at once.
    """
    # lazy: ROS (the QoS module builds rclpy profiles)
    from diagnostic_msgs.msg import DiagnosticArray
    from hammer_msgs_py.qos import topic_qos

    pub = node.create_publisher(DiagnosticArray, Topics.DIAGNOSTICS, topic_qos(Topics.DIAGNOSTICS))

    def publish_now() -> None:
        pub.publish(to_array(node.get_clock().now().to_msg(), reports_fn()))

    node.create_timer(period_s, publish_now)
    setattr(node, _FIRST_REPORT_ATTR, (publish_now, pub))   # for publish_first_reports
    return publish_now


_FIRST_REPORT_ATTR = "_hammer_first_report"


# After a node is built, how long and how often its /diagnostics readers are counted, so that
# each reader that matches meanwhile gets a report at once (steady time).
FIRST_REPORT_WATCH_S = 30.0
FIRST_REPORT_POLL_S = 0.02


def publish_first_reports(nodes: Iterable[Node]) -> None:
    """Publish the /diagnostics report of each of ``nodes`` that has one (attach_diagnostics)
    now, once the node is built, instead of a period after: a started process says at once
    that it is up. That report reaches only the readers already matched (the topic keeps no
    history), and at start-up there are usually none yet; so for FIRST_REPORT_WATCH_S the
    node also reports whenever its count of readers has grown (looked at every
    FIRST_REPORT_POLL_S): a watcher that joins then (the cell, the page, ``cellctl status``)
    hears from it at once. (Not with a matched-event callback: with rclpy's EventsExecutor
    one made the process crash.) The executables do this (run_node); graphs built
    in-process keep their timers alone."""
    from rclpy.clock import Clock, ClockType  # lazy: ROS

    for node in nodes:
        first = getattr(node, _FIRST_REPORT_ATTR, None)
        if first is None:
            continue
        delattr(node, _FIRST_REPORT_ATTR)
        publish_now, pub = first
        publish_now()
        _report_to_new_readers(node, publish_now, pub, Clock(clock_type=ClockType.STEADY_TIME))


def _report_to_new_readers(node: Node, publish_now: Callable[[], None], pub: Any, clock: "Clock") -> None:
    seen = pub.get_subscription_count()
    until_ns = clock.now().nanoseconds + int(FIRST_REPORT_WATCH_S * 1e9)

    def look() -> None:
        nonlocal seen
        readers = pub.get_subscription_count()
        if readers > seen:
            publish_now()
        seen = readers
        if clock.now().nanoseconds >= until_ns:
            node.destroy_timer(timer)

    timer = node.create_timer(FIRST_REPORT_POLL_S, look, clock=clock)


def destroyed_if_init_fails(cls: type[NodeT]) -> type[NodeT]:
    """Class decorator for a Node subclass: a constructor that raises (a refused parameter)
    destroys the half-built node, so that it does not stay on the graph under its name for
    the life of the process (where it would make the next node of that name a duplicate)."""
    init = cls.__init__

    @functools.wraps(init)
    def __init__(self: NodeT, *args: Any, **kwargs: Any) -> None:
        try:
            init(self, *args, **kwargs)
        except BaseException:
            try:
                self.destroy_node()
            except Exception:  # noqa: BLE001 - the base constructor itself failed: nothing to destroy
                pass
            raise

    setattr(cls, "__init__", __init__)  # mypy refuses assigning to a method directly
    return cls
