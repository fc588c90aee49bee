"""``cellctl``: drive a running cell from a terminal without the ros2 CLI.

    cellctl arm | disarm | estop | reset      controller services
    cellctl strike | stop                     planner services
    cellctl status                            one controller status sample and the diagnostics
    cellctl jobs [--limit N] | job ID         the forging records: past jobs, one job's blows
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING, Any, Sequence

from hammer_msgs_py import ContractError, Services, Topics
from hammer_msgs_py.diagnostics import LEVEL_NAMES, level_of
from hammer_msgs_py.records_messages import default_records_url
from hammer_msgs_py.runtime import make_executor, parse_args, spin_until

if TYPE_CHECKING:   # for the annotations only: rclpy is loaded once the arguments are parsed
    from rclpy.executors import Executor
    from rclpy.node import Node

# The shell's code for a process ended by SIGPIPE: the reader closed the pipe (`| head`).
EXIT_BROKEN_PIPE = 128 + 13

COMMANDS = {
    "arm": (Services.ARM, True),
    "disarm": (Services.ARM, False),
    "estop": (Services.ESTOP, None),
    "reset": (Services.RESET, None),
    "strike": (Services.STRIKE, None),
    "stop": (Services.STOP, None),
}


# Read from the records database (no ROS): what the page's Jobs view shows (docs/RECORDS.md).
RECORDS_COMMANDS = ("jobs", "job")


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("command", choices=[*COMMANDS, "status", *RECORDS_COMMANDS])
    parser.add_argument("job_id", nargs="?", metavar="ID", help="job: the job's id (as cellctl jobs lists it)")
    parser.add_argument("--records-url", default=default_records_url(),
                        help="records database (default: $HAMMER_RECORDS_URL, else %(default)s)")
    parser.add_argument("--limit", type=int, default=50, help="jobs: how many of the newest (default 50)")
    parser.add_argument("--timeout-s", type=float, default=10.0,
                        help="how long to wait for the service or topic (default 10 s)")


def call(node: Node, executor: Executor, command: str, timeout_s: float) -> tuple[bool, str]:
    from std_srvs.srv import SetBool, Trigger  # lazy: ROS messages, after the arguments are parsed

    name, value = COMMANDS[command]
    srv_type = SetBool if value is not None else Trigger
    client = node.create_client(srv_type, name)
    if not spin_until(executor, client.service_is_ready, timeout_s):
        return False, f"service {name} not available (is the cell running on this ROS_DOMAIN_ID?)"
    request = SetBool.Request(data=value) if value is not None else Trigger.Request()
    future = client.call_async(request)
    if not spin_until(executor, future.done, timeout_s):
        return False, f"no response from {name}"
    result = future.result()
    return bool(result.success), result.message


def status(node: Node, executor: Executor, timeout_s: float) -> tuple[bool, str]:
    # Lazy: ROS messages, loaded once the arguments are parsed.
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray

    # Lazy too: the contract's adapters and QoS profiles load rclpy.
    from hammer_msgs_py.adapters import ControllerStatus
    from hammer_msgs_py.qos import topic_qos

    got: dict[str, Any] = {}  # "status": the first status message; "diag": name -> status
    node.create_subscription(Float64MultiArray, Topics.CONTROLLER_STATUS,
                             lambda m: got.setdefault("status", m), topic_qos(Topics.CONTROLLER_STATUS))

    # A def, not a lambda: rclpy types a callback's message as an unbound TypeVar.
    def keep_statuses(msg: DiagnosticArray) -> None:
        got.setdefault("diag", {}).update({s.name: s for s in msg.status})

    node.create_subscription(DiagnosticArray, Topics.DIAGNOSTICS, keep_statuses,
                             topic_qos(Topics.DIAGNOSTICS))
    spin_until(executor, lambda: "status" in got, timeout_s)
    spin_until(executor, lambda: False, min(timeout_s, 1.5))  # a diagnostics period
    lines = []
    if "status" in got:
        try:
            s = ControllerStatus.from_msg(got["status"])
            lines.append(f"controller: mode {s.mode}, armed {s.armed}, estop {s.estop_latched}, "
                         f"reference {s.reference_m:.4f} m, ram {s.measured_m:.4f} m, "
                         f"valve {s.output_ma:.2f} mA")
        except ContractError as err:
            lines.append(f"controller status refused: {err}")
    for name, st in sorted(got.get("diag", {}).items()):
        level = LEVEL_NAMES.get(level_of(st), "?")
        lines.append(f"{name}: {level} {st.message}")
    return bool(lines), "\n".join(lines) or "no status or diagnostics received"


def records(command: str, job_id: str | None, url: str, limit: int) -> tuple[bool, str]:
    """``jobs`` or ``job ID`` from the records database, as the page's Jobs view shows them
    (its columns: page_model.record_columns, as the page's server gives them)."""
    # Lazy: SQLAlchemy, and the page's model (the ROS message packages), for these two commands only.
    from hammer_control.hmi.page_model import record_columns
    from hammer_control.records.records_store import RecordsReader, RecordsUnavailable, redacted_url
    from hammer_control.records.records_tables import job_text, jobs_text

    reader = RecordsReader(url)
    try:
        if command == "jobs":
            jobs = reader.jobs(limit)
            return True, jobs_text(jobs, record_columns(jobs))
        if not job_id:
            return False, "which job? cellctl job ID (cellctl jobs lists them)"
        job = reader.job(job_id)
        if job is None:
            return False, f"no job {job_id!r} in {redacted_url(url)}"
        return True, job_text(job, record_columns([job, *job["blows"], *job["events"]]))
    except (RecordsUnavailable, ValueError) as err:
        return False, str(err)
    finally:
        reader.close()


def main(argv: Sequence[str] | None = None) -> int:
    """:func:`run`, ending quietly (no traceback) when the reader of stdout has gone."""
    try:
        try:
            return run(argv)
        finally:
            sys.stdout.flush()  # so a closed pipe shows here, not at interpreter exit
    except BrokenPipeError:
        # Later writes (the interpreter's final flush) go nowhere instead of failing again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_BROKEN_PIPE


def run(argv: Sequence[str] | None = None) -> int:
    args, argv = parse_args("cellctl", __doc__.strip().splitlines()[0], argv, _add_arguments)
    if args.command in RECORDS_COMMANDS:
        ok, text = records(args.command, args.job_id, args.records_url, args.limit)
        print(text if ok else f"{args.command}: failed: {text}")
        return 0 if ok else 1
    import rclpy  # lazy: ROS, once the arguments are parsed (--help and a usage error need none)

    rclpy.init(args=argv)
    node = rclpy.create_node("cellctl")
    executor = make_executor()
    executor.add_node(node)
    try:
        if args.command == "status":
            ok, text = status(node, executor, args.timeout_s)
        else:
            ok, text = call(node, executor, args.command, args.timeout_s)
        print(f"{args.command}: {'ok' if ok else 'failed'}{': ' + text if text else ''}")
        return 0 if ok else 1
    finally:
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
