"""Messages of the contract: a valid example of every adapter kind, and a generic mutator
that corrupts any ROS message through its own field introspection.

A topic whose adapter is not known here still gets an example (the type's default
message) and every field mutation, so a new topic is fuzzed without editing this module.
"""
from __future__ import annotations

import dataclasses
import importlib
import random

from service_msgs.msg import ServiceEventInfo

from hammer_msgs_py import labelled, names
from hammer_msgs_py.adapters import (BarProfile, HammerState, JoyInput, ManipulatorMove, ManipulatorState,
                                     ReferenceTrajectory, ValveCommand, _Labelled)
from hammer_msgs_py.contract import LABELLED_KINDS
from hammer_msgs_py.errors import ContractError
from hammer_msgs_py.names import ReferenceWindow

from hammer_control.lab.fuzz.values import weird_float, weird_int, weird_string

_INT_RANGES = {"int8": (-2 ** 7, 2 ** 7 - 1), "uint8": (0, 255), "int16": (-2 ** 15, 2 ** 15 - 1),
               "uint16": (0, 2 ** 16 - 1), "int32": (-2 ** 31, 2 ** 31 - 1), "uint32": (0, 2 ** 32 - 1),
               "int64": (-2 ** 63, 2 ** 63 - 1), "uint64": (0, 2 ** 64 - 1), "char": (0, 255),
               "byte": (0, 255), "octet": (0, 255)}
_FLOAT_TYPES = ("double", "float")


def _vocabulary() -> tuple[str, ...]:
    """Names a corrupted string is made from: joints, windows, the labelled kinds' labels
    (joined, reordered, with one missing, repeated or unknown)."""
    words = list(names.STATE_JOINTS) + list(ReferenceWindow.ALL) + list(names.CONTROLLER_MODES)
    sep = labelled.LABEL_SEPARATOR
    for kind in LABELLED_KINDS:
        labels = list(kind.labels())
        words += [sep.join(labels), sep.join(labels[::-1]), sep.join(labels[1:]),
                  sep.join(labels + labels[:1]), sep.join(labels[:-1] + ["unknown"]), *labels]
    return tuple(dict.fromkeys(words))


VOCABULARY = _vocabulary()


# ------------------------------------------------------------------ valid examples
def _labelled_example(kind, rng: random.Random, now_s: float):
    values = []
    for item, (low, high) in zip(dataclasses.fields(kind), kind.LIMITS.values()):
        if item.name == "sample_time_s":
            values.append(now_s)
        elif item.type in ("int", "bool"):
            values.append(int(rng.randint(int(low), int(min(high, low + 3)))))
        else:
            high = min(high, low + 100.0)
            values.append(rng.uniform(low, high))
    return kind(*values)


def _state_example(rng, now_s):
    return HammerState(now_s, rng.uniform(0.0, 1.0), rng.uniform(-3.0, 3.0),
                       rng.uniform(-0.03, 0.03), rng.uniform(-0.5, 0.5))


def _reference_example(rng, now_s):
    n = rng.choice((0, 1, 1, 2, 5))
    times = tuple(0.004 * (i + 1) * rng.choice((1, 10)) for i in range(n))
    times = tuple(sorted(set(times)))
    positions = tuple(rng.uniform(0.1, 0.9) for _ in times)
    velocities = tuple(0.0 for _ in times) if rng.random() < 0.5 else None
    start = rng.choice((0.0, now_s))
    return ReferenceTrajectory(start, times, positions, velocities, rng.choice(ReferenceWindow.ALL))


def _joy_example(rng, now_s):
    return JoyInput(now_s, tuple(rng.uniform(-1.0, 1.0) for _ in range(rng.choice((2, 6, 8)))),
                    tuple(rng.randint(0, 1) for _ in range(rng.choice((5, 8, 12)))))


def _manipulator_state_example(rng, now_s):
    return ManipulatorState(now_s, rng.uniform(0.0, 2.0), rng.uniform(-3.0, 3.0), rng.uniform(-0.02, 0.0),
                            rng.uniform(-0.5, 0.5), rng.uniform(-3.0, 3.0))


def _manipulator_move_example(rng, now_s):
    n = rng.choice((2, 3))
    return ManipulatorMove(tuple((1.0 + 2.0 * i, rng.uniform(0.0, 2.0), rng.choice((0.0, 1.5707963))) for i in range(n)))


def _bar_example(rng, now_s):
    n = rng.choice((1, 3, 10))
    return BarProfile(now_s, rng.randint(0, 5), 0, rng.uniform(0.0, 0.01), tuple(0.01 * (i + 0.5) for i in range(n)),
                      tuple(0.01 for _ in range(n)), tuple(rng.uniform(0.09, 0.12) for _ in range(n)),
                      tuple(rng.uniform(0.09, 0.12) for _ in range(n)))


EXAMPLES = {
    ManipulatorState: _manipulator_state_example,
    ManipulatorMove: _manipulator_move_example,
    BarProfile: _bar_example,
    HammerState: _state_example,
    ReferenceTrajectory: _reference_example,
    JoyInput: _joy_example,
    ValveCommand: lambda rng, now_s: ValveCommand(rng.uniform(-20.0, 20.0)),
}


def valid_example(adapter, msg_type, rng: random.Random, now_s: float):
    """A message the contract accepts (the type's default where no adapter is known)."""
    if adapter is not None and issubclass(adapter, _Labelled):
        return _labelled_example(adapter, rng, now_s).to_msg()
    make = EXAMPLES.get(adapter)
    if make is None:
        return _service_event_example(msg_type, rng) if _is_service_event(msg_type) else msg_type()
    return make(rng, now_s).to_msg()


def _is_service_event(msg_type) -> bool:
    return msg_type.__name__.endswith("_Event") and "info" in msg_type.get_fields_and_field_types()


def _service_event_example(msg_type, rng: random.Random):
    """A service's introspection event as rcl makes one at the server: the request as it
    arrives, or the answer as it goes out (a forged one, as any process can publish)."""
    event = msg_type()
    answer = rng.random() < 0.5
    event.info.event_type = ServiceEventInfo.RESPONSE_SENT if answer else ServiceEventInfo.REQUEST_RECEIVED
    event.info.sequence_number = rng.randrange(1, 1000)
    event.info.client_gid = [rng.randrange(256) for _ in range(16)]
    part = "response" if answer else "request"
    getattr(event, part).append(_message_class(_element_type(msg_type.get_fields_and_field_types()[part]))())
    return event


# ------------------------------------------------------------------ generic mutation
def _slots(msg):
    """(owner, field name, type string) of every field of a message, nested ones included."""
    for field, type_name in msg.get_fields_and_field_types().items():
        yield msg, field, type_name
        value = getattr(msg, field)
        if hasattr(value, "get_fields_and_field_types"):
            yield from _slots(value)
        elif type_name.startswith("sequence<") and "/" in type_name:
            for item in value:
                yield from _slots(item)


def _element_type(type_name: str) -> str:
    inner = type_name[len("sequence<"):-1] if type_name.startswith("sequence<") else type_name.split("[")[0]
    return inner.split(",")[0]


def _scalar(rng, type_name: str, current=None):
    base = type_name.split("<")[0]
    if base in _FLOAT_TYPES:
        typical = float(current) if isinstance(current, float) and current == current and abs(current) < 1e300 else 1.0
        value = weird_float(rng, typical or 1.0)
        return value if base == "double" or abs(value) < 3e38 or value != value else rng.choice((1e38, -1e38))
    if base in _INT_RANGES:
        return weird_int(rng, *_INT_RANGES[base])
    if base == "boolean":
        return rng.random() < 0.5
    if base in ("string", "wstring"):
        return weird_string(rng, VOCABULARY)
    return None


SERVICE_PART_SUFFIXES = ("_Request", "_Response", "_Event")  # rosidl's names for a service's messages


def _message_class(type_name: str):
    """The class of a nested message type as rosidl names it (``pkg/Type``, or
    ``pkg/srv/Type_Request`` and its like inside a service's introspection event)."""
    package, name = type_name.split("/")[0], type_name.split("/")[-1]
    kind = "srv" if name.endswith(SERVICE_PART_SUFFIXES) else "msg"
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def _new_element(rng, element_type: str, like):
    if "/" in element_type:  # a message: a copy of a neighbour, or the default one
        if like is not None and rng.random() < 0.7:
            return _copy(like)
        return mutate_message(rng, _message_class(element_type)())
    return _scalar(rng, element_type, like)


def _copy(msg):
    clone = type(msg)()
    for field in msg.get_fields_and_field_types():
        value = getattr(msg, field)
        if hasattr(value, "get_fields_and_field_types"):
            value = _copy(value)
        elif isinstance(value, list) and value and hasattr(value[0], "get_fields_and_field_types"):
            value = [_copy(v) for v in value]
        setattr(clone, field, value)
    return clone


def mutate_message(rng: random.Random, msg):
    """``msg`` with one to three fields corrupted in place, each as its type allows: a
    number made NaN, inf, huge or off by a little, a name almost right, a sequence
    lengthened, shortened, emptied, reordered (times no longer increasing) or repeated."""
    for _ in range(rng.choice((1, 1, 2, 3))):
        slots = list(_slots(msg))
        if not slots:
            return msg
        owner, field, type_name = rng.choice(slots)
        value = getattr(owner, field)
        try:
            if type_name.startswith("sequence<") or type_name.endswith("]"):
                element = _element_type(type_name)
                items = list(value)
                op = rng.randrange(6)
                bounded = type_name.endswith("]") and "<=" not in type_name
                if op == 0 and items:
                    i = rng.randrange(len(items))
                    if "/" not in element:
                        items[i] = _scalar(rng, element, items[i])
                    else:
                        mutate_message(rng, items[i])
                elif op == 1 and not bounded:
                    items = items[:rng.randrange(len(items) + 1)]
                elif op == 2 and not bounded:
                    like = items[-1] if items else None
                    items += [_new_element(rng, element, like) for _ in range(rng.choice((1, 2, 40)))]
                elif op == 3:
                    rng.shuffle(items)
                elif op == 4:
                    items = items[::-1]
                elif not bounded and items:
                    items = items + items[:1]
                if any(v is None for v in items):
                    continue
                setattr(owner, field, items)
            elif hasattr(value, "get_fields_and_field_types"):
                mutate_message(rng, value)
            else:
                new = _scalar(rng, type_name, value)
                if new is not None:
                    setattr(owner, field, new)
        except (AssertionError, TypeError, ValueError, OverflowError):
            continue  # a value the message type cannot hold: the wire cannot carry it either
    return msg


# ------------------------------------------------------------------ the contract's verdict
def contract_refuses(adapter, data) -> bool | None:
    """True if the adapter refuses ``data`` (bytes or a message) with a ContractError, False
    if it accepts it, None where the topic has no adapter. Any other exception escapes: a
    crash of the adapter itself."""
    if adapter is None:
        return None
    if isinstance(data, (bytes, bytearray)):
        if not hasattr(adapter, "from_bytes"):
            return None
        decode = adapter.from_bytes
    else:
        decode = adapter.from_msg
    try:
        decode(data)
    except ContractError:
        return True
    return False
