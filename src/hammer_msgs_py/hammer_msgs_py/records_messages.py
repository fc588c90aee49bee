"""Forging records on the graph: job events and audit entries, one JSON object per message.

``/hammer/planner/jobs`` carries a :class:`JobEvent` when a program starts and when it ends;
``/hammer/audit`` an :class:`AuditEntry` for every operator command a node accepted or
refused.  Both ride in a std_msgs/msg/String.  ``from_json`` / ``from_msg`` refuse anything
malformed with a :class:`ContractError` (not JSON, not an object, a field missing or extra,
a wrong type, NaN or infinity, a string or the whole message too long); ``to_msg`` checks
the same, so a node cannot publish what the records node would refuse.  Plain Python: the
module loads without ROS.  docs/RECORDS.md.
"""
from __future__ import annotations

import json
import math
import os
import uuid
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Self

from hammer_msgs_py.errors import ContractError
from hammer_msgs_py.names import RAM_HEIGHT_MAX_M

if TYPE_CHECKING:  # annotations only: the module loads without ROS
    from std_msgs.msg import String

MAX_MESSAGE_BYTES = 16 * 1024  # the whole JSON text, UTF-8
MAX_LABEL_CHARS = 64  # part_id, steel (an operator types them)
MAX_NAME_CHARS = 128  # program, source, command, parameter and argument names
MAX_REASON_CHARS = 1000
MAX_ARGUMENT_DEPTH = 8  # nesting of an audit entry's arguments (lists and objects)
JOB_ID_HEX_DIGITS = 32  # uuid4().hex

JOB_STARTED, JOB_ENDED = "started", "ended"
JOB_EVENTS = (JOB_STARTED, JOB_ENDED)
JOB_OUTCOMES = ("completed", "stopped", "aborted", "refused")  # of an ended job
AUDIT_ACCEPTED, AUDIT_REFUSED = "accepted", "refused"
AUDIT_RESULTS = (AUDIT_ACCEPTED, AUDIT_REFUSED)
HMI_SOURCE_PREFIX = "hmi:"  # source of a command the page's user gave: "hmi:<user>"

RECORDS_URL_ENV = "HAMMER_RECORDS_URL"
RECORDS_DB_RELATIVE = Path("forging-cell") / "records.db"  # under the XDG state directory


def default_records_url() -> str:
    """The records database every reader and writer uses unless told otherwise:
    ``$HAMMER_RECORDS_URL`` when set, else a SQLite file under the XDG state directory
    (``$XDG_STATE_HOME``, or ``~/.local/state`` when that is unset or not absolute)."""
    url = os.environ.get(RECORDS_URL_ENV, "")
    if url:
        return url
    state = os.environ.get("XDG_STATE_HOME", "")
    base = Path(state) if state and Path(state).is_absolute() else Path.home() / ".local" / "state"
    return f"sqlite:///{base / RECORDS_DB_RELATIVE}"


def new_job_id() -> str:
    """A fresh job id: 32 lowercase hex digits."""
    return uuid.uuid4().hex


def label_problem(value: object, max_chars: int) -> str | None:
    """Why ``value`` is no label of at most ``max_chars`` printable characters (None when
    it is one; the empty string is one).  Shared with the planner's part_id and steel."""
    if not isinstance(value, str):
        return "expected a string"
    if len(value) > max_chars:
        return f"longer than {max_chars} characters ({len(value)})"
    if not value.isprintable():
        return "must be printable characters only (no control characters or line breaks)"
    return None


def _label(field_name: str, value: object, max_chars: int, *, empty: bool = True) -> str:
    problem = label_problem(value, max_chars)
    if problem:
        raise ContractError(field_name, value, problem)
    assert isinstance(value, str)  # label_problem refused anything else
    if not empty and not value:
        raise ContractError(field_name, value, "must not be empty")
    return value


def _reason(field_name: str, value: object) -> str:
    # A reason may span lines (an exception's text), so only its length is bounded.
    if not isinstance(value, str):
        raise ContractError(field_name, value, "expected a string")
    if len(value) > MAX_REASON_CHARS:
        raise ContractError(field_name, value[:80] + "...",
                            f"longer than {MAX_REASON_CHARS} characters ({len(value)})")
    return value


def _number(field_name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ContractError(field_name, value, "expected a number")
    try:
        number = float(value)
    except OverflowError:  # a whole number beyond any float
        raise ContractError(field_name, "<a huge whole number>", "must be finite") from None
    if not math.isfinite(number):
        raise ContractError(field_name, value, "must be finite")
    return number


def _stamp(field_name: str, value: object) -> float:
    stamp = _number(field_name, value)
    if stamp < 0.0:
        raise ContractError(field_name, value, "must be >= 0 (s since the epoch)")
    return stamp


def _height(field_name: str, value: object) -> float:
    height = _number(field_name, value)
    if not 0.0 <= height <= RAM_HEIGHT_MAX_M:
        raise ContractError(field_name, value, f"outside [0.0, {RAM_HEIGHT_MAX_M}] m")
    return height


def _choice(field_name: str, value: object, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ContractError(field_name, value, f"expected one of {list(choices)}")
    return value


def _parameters(field_name: str, value: object) -> dict[str, float | int | str | bool]:
    """A flat object of scalars: what a node's parameters stood at."""
    if not isinstance(value, dict):
        raise ContractError(field_name, value, "expected an object")
    checked: dict[str, float | int | str | bool] = {}
    for key, item in value.items():
        name = _label(f"{field_name}.<key>", key, MAX_NAME_CHARS, empty=False)
        where = f"{field_name}.{name}"
        if isinstance(item, bool):
            checked[name] = item
        elif isinstance(item, (int, float)):
            _number(where, item)  # refuses NaN and infinity, keeps int an int
            checked[name] = item
        elif isinstance(item, str):
            checked[name] = _reason(where, item)
        else:
            raise ContractError(where, item, "expected a number, a string or a boolean")
    return checked


def _json_value(field_name: str, value: object, depth: int) -> Any:
    """Any JSON value (finite numbers, bounded strings and nesting)."""
    if depth > MAX_ARGUMENT_DEPTH:
        raise ContractError(field_name, "...", f"nested deeper than {MAX_ARGUMENT_DEPTH}")
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, (int, float)):
        _number(field_name, value)
        return value
    if isinstance(value, str):
        return _reason(field_name, value)
    if isinstance(value, (list, tuple)):
        return [_json_value(f"{field_name}[{i}]", item, depth + 1) for i, item in enumerate(value)]
    if isinstance(value, dict):
        return _json_object(field_name, value, depth)
    raise ContractError(field_name, value, "expected a JSON value")


def _json_object(field_name: str, value: object, depth: int = 1) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ContractError(field_name, value, "expected an object")
    return {_label(f"{field_name}.<key>", key, MAX_NAME_CHARS, empty=False):
            _json_value(f"{field_name}.{key}", item, depth + 1) for key, item in value.items()}


def _refuse_constant(constant: str) -> float:
    raise ContractError("<json>", constant, "NaN and infinity are not JSON numbers")


class _JsonRecord:
    """Shared machinery: one dataclass <-> one JSON object in a std_msgs/msg/String."""

    KIND: ClassVar[str]

    def validate(self) -> None:
        raise NotImplementedError

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))  # type: ignore[arg-type]  # subclasses are dataclasses

    def to_dict(self) -> dict[str, Any]:
        self.validate()
        return {name: getattr(self, name) for name in self.field_names()}

    def to_json(self) -> str:
        # ASCII (escapes for the rest), so any string, even a lone surrogate, goes on the wire.
        text = json.dumps(self.to_dict(), allow_nan=False, separators=(",", ":"))
        size = len(text)
        if size > MAX_MESSAGE_BYTES:
            raise ContractError(self.KIND, f"{size} bytes", f"longer than {MAX_MESSAGE_BYTES} bytes")
        return text

    def to_msg(self) -> String:
        from std_msgs.msg import String  # lazy: ROS message package (the module loads without ROS)

        return String(data=self.to_json())

    @classmethod
    def from_dict(cls, obj: object) -> Self:
        if not isinstance(obj, dict):
            raise ContractError(cls.KIND, type(obj).__name__, "expected a JSON object")
        expected = set(cls.field_names())
        missing = sorted(expected - obj.keys())
        if missing:
            raise ContractError(f"{cls.KIND}.{missing[0]}", None, f"missing (fields missing: {missing})")
        extra = sorted(str(key) for key in obj.keys() - expected)
        if extra:
            raise ContractError(f"{cls.KIND}.{extra[0]}", obj[extra[0]] if extra[0] in obj else None,
                                f"not a field (extra fields: {extra})")
        record = cls(**obj)
        record.validate()
        return record

    @classmethod
    def from_json(cls, text: object) -> Self:
        if isinstance(text, bytes):
            raise ContractError(cls.KIND, "bytes", "expected JSON text, not bytes")
        if not isinstance(text, str):
            raise ContractError(cls.KIND, type(text).__name__, "expected JSON text")
        size = len(text.encode("utf-8", errors="surrogatepass"))
        if size > MAX_MESSAGE_BYTES:
            raise ContractError(cls.KIND, f"{size} bytes", f"longer than {MAX_MESSAGE_BYTES} bytes")
        try:
            obj = json.loads(text, parse_constant=_refuse_constant)
        except ContractError as err:
            raise ContractError(cls.KIND, err.value, err.reason) from None
        except (ValueError, RecursionError) as err:
            raise ContractError(cls.KIND, text[:80], f"not JSON: {err}") from None
        return cls.from_dict(obj)

    @classmethod
    def from_msg(cls, msg: String) -> Self:
        return cls.from_json(msg.data)


@dataclass(frozen=True)
class JobEvent(_JsonRecord):
    """A program (or job) started or ended on the planner, on ``/hammer/planner/jobs``.

    The ended event repeats the started one's fields (same ``job_id``) with the outcome and
    its reason; ``stamp_s`` is the planner's clock (s since the epoch, simulated when it
    runs on /clock); heights are the workpiece's on the anvil, m; ``target_height_m`` is
    None for a program without a target height.
    """

    job_id: str
    event: str
    stamp_s: float
    program: str
    parameters: dict[str, float | int | str | bool]
    part_id: str
    steel: str
    start_height_m: float
    target_height_m: float | None
    outcome: str = ""
    reason: str = ""

    KIND: ClassVar[str] = "JobEvent"

    def validate(self) -> None:
        job_id = self.job_id
        if (not isinstance(job_id, str) or len(job_id) != JOB_ID_HEX_DIGITS
                or any(c not in "0123456789abcdef" for c in job_id)):
            raise ContractError("JobEvent.job_id", job_id, f"expected {JOB_ID_HEX_DIGITS} lowercase hex digits")
        _choice("JobEvent.event", self.event, JOB_EVENTS)
        _stamp("JobEvent.stamp_s", self.stamp_s)
        _label("JobEvent.program", self.program, MAX_NAME_CHARS, empty=False)
        _parameters("JobEvent.parameters", self.parameters)
        _label("JobEvent.part_id", self.part_id, MAX_LABEL_CHARS)
        _label("JobEvent.steel", self.steel, MAX_LABEL_CHARS)
        _height("JobEvent.start_height_m", self.start_height_m)
        if self.target_height_m is not None:
            _height("JobEvent.target_height_m", self.target_height_m)
        if self.event == JOB_STARTED:
            if self.outcome != "":
                raise ContractError("JobEvent.outcome", self.outcome, "must be empty when the job started")
        else:
            _choice("JobEvent.outcome", self.outcome, JOB_OUTCOMES)
        _reason("JobEvent.reason", self.reason)

    def ended(self, stamp_s: float, outcome: str, reason: str) -> "JobEvent":
        """The ended event of this started job."""
        return JobEvent(self.job_id, JOB_ENDED, stamp_s, self.program, dict(self.parameters), self.part_id,
                        self.steel, self.start_height_m, self.target_height_m, outcome, reason)


@dataclass(frozen=True)
class AuditEntry(_JsonRecord):
    """One operator command and what became of it, on ``/hammer/audit``.

    ``source`` is the node that took the command, or ``hmi:<user>`` for the page's user;
    ``arguments`` any JSON object (the request's fields); ``stamp_s`` the node's clock.
    """

    stamp_s: float
    source: str
    command: str
    arguments: dict[str, Any] = field(default_factory=dict)
    result: str = AUDIT_ACCEPTED
    reason: str = ""

    KIND: ClassVar[str] = "AuditEntry"

    def validate(self) -> None:
        _stamp("AuditEntry.stamp_s", self.stamp_s)
        source = _label("AuditEntry.source", self.source, MAX_NAME_CHARS, empty=False)
        if source == HMI_SOURCE_PREFIX:
            raise ContractError("AuditEntry.source", source, f"expected {HMI_SOURCE_PREFIX}<user>")
        _label("AuditEntry.command", self.command, MAX_NAME_CHARS, empty=False)
        _json_object("AuditEntry.arguments", self.arguments)
        _choice("AuditEntry.result", self.result, AUDIT_RESULTS)
        _reason("AuditEntry.reason", self.reason)
