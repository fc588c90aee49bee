"""What the operator's page shows and sends, as plain data (no rclpy, no web server).

The node feeds controller status samples, blow reports and diagnostics in; out come the JSON
messages the page draws. The page's planner form comes back as text, and is turned into
parameter values by the planner's own specs: a field that does not parse as the spec's
type goes to the planner as it was typed, so the refusal the page shows is the node's.
"""
from __future__ import annotations

import csv
import io
import time
from typing import Any, Iterable, Mapping, Sequence

from hammer_msgs_py import CONTROLLER_MODES, VALVE_CURRENT_MAX_MA, VALVE_CURRENT_MIN_MA
from hammer_msgs_py.adapters import BlowReport, ControllerStatus
from hammer_msgs_py.diagnostics import LEVEL_NAMES, level_of
from hammer_msgs_py.names import RAM_HEIGHT_MAX_M, RAM_HEIGHT_MIN_M, SERVO_STROKE_M, Nodes
from hammer_msgs_py.parameters import ParamSpec
from hammer_msgs_py.params_controller import CONTROLLER_PARAMS
from hammer_msgs_py.params_planner import PLANNER_PARAMS

# The planner parameters the page sets (the paper's "strike energy and frequency", the pass
# to forge, and the part and steel its record names), and those it only reads for the
# progress bar.
PLANNER_FIELDS = ("program", "energy_j", "blow_rate_per_min", "target_height_m", "part_id", "steel")
PLANNER_READ = PLANNER_FIELDS + ("workpiece_height_m",)
PLANNER_SPECS = {spec.name: spec for spec in PLANNER_PARAMS}

# Blows the page's rate figure is taken over (the newest ones).
RATE_WINDOW_BLOWS = 5

# Unit of a label or parameter, read from its name's suffix (the contract's naming rule).
_SUFFIX_UNITS = (("_per_min", "1/min"), ("_mps", "m/s"), ("_ma", "mA"), ("_j", "J"),
                 ("_m", "m"), ("_s", "s"), ("_c", "°C"))


def unit_of(name: str) -> str:
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return ""


def title_of(name: str) -> str:
    """A label or parameter name as a column title: its unit suffix off, words spaced."""
    for suffix, _unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            name = name[:-len(suffix)]
            break
    return name.replace("_", " ")


# The blow log's columns: the contract's labels, and beside the delivered energy its error
# against the request (derived here, not part of the contract or the CSV).
ENERGY_ERROR_KEY = "energy_error_pct"


def blow_columns() -> list[dict[str, str | bool]]:
    """Key, title, unit; a stamp (unit s, wall-clock time on the realtime cell) shows as the
    time of day, so its column has no unit."""
    columns: list[dict[str, str | bool]] = []
    for label in BlowReport.labels():
        unit = unit_of(label)
        clock = label == "sample_time_s"
        columns.append({"key": label, "title": "time" if clock else title_of(label),
                        "unit": "" if clock else unit, "format": "clock" if clock else unit,
                        "derived": False})
        if label == "delivered_energy_j":
            columns.append({"key": ENERGY_ERROR_KEY, "title": "energy error", "unit": "%", "format": "%",
                            "derived": True})
    return columns


def field_value(name: str, text: str) -> Any:
    """The page's text for planner parameter ``name`` as the type its spec declares.

    Text that is not a number of that type is passed on unchanged (a string): the planner
    then refuses it with its own reason, as it would from the ROS CLI.
    """
    spec = PLANNER_SPECS[name]
    text = text.strip()
    if isinstance(spec.default, bool) or isinstance(spec.default, str):
        return text
    try:
        if isinstance(spec.default, int):
            return int(text)
        return float(text)
    except ValueError:
        return text


def planner_request(form: Mapping[str, Any]) -> dict[str, Any]:
    """The parameter values of a submitted form: the page's fields only, blanks left out."""
    unknown = sorted(set(form) - set(PLANNER_FIELDS))
    if unknown:
        raise ValueError(f"not a field of the page: {', '.join(unknown)}")
    return {name: field_value(name, str(text)) for name, text in form.items()
            if str(text).strip() != ""}


# The engineer's parameter form: every parameter a running controller or planner takes
# (not the read-only ones), by node.
ENGINEERING_SPECS: dict[str, dict[str, ParamSpec]] = {
    node: {spec.name: spec for spec in specs if not spec.read_only}
    for node, specs in ((Nodes.CONTROLLER, CONTROLLER_PARAMS), (Nodes.PLANNER, PLANNER_PARAMS))}


def parameter_value(spec: ParamSpec, text: str) -> Any:
    """The engineer's text as ``spec``'s type (true/false for a flag); anything else goes
    on as typed, for the node to refuse with its own reason."""
    text = text.strip()
    if isinstance(spec.default, bool):
        return {"true": True, "false": False}.get(text.lower(), text)
    if isinstance(spec.default, (int, float)):
        try:
            return int(text) if isinstance(spec.default, int) else float(text)
        except ValueError:
            return text
    return text


def parameter_request(form: Mapping[str, Any]) -> tuple[str, dict[str, Any]]:
    """(node, {name: value}) of the engineer's form ``{"node", "name", "value"}``;
    ValueError with the reason for anything else."""
    if set(form) != {"node", "name", "value"}:
        raise ValueError('a parameter change is {"node": ..., "name": ..., "value": ...}')
    node, name, value = form["node"], form["name"], form["value"]
    if node not in ENGINEERING_SPECS:
        raise ValueError(f"not a node whose parameters the page sets: {node!r} "
                         f"(one of {', '.join(ENGINEERING_SPECS)})")
    spec = ENGINEERING_SPECS[node].get(name) if isinstance(name, str) else None
    if spec is None:
        raise ValueError(f"{node} has no parameter {name!r} that a running node takes")
    if str(value).strip() == "":
        raise ValueError("nothing to set: the value is blank")
    return node, {name: parameter_value(spec, str(value))}


def engineering_config() -> dict[str, list[dict[str, Any]]]:
    """The engineer's form: per node its parameters, described by the contract's specs."""
    return {node: [{"name": s.name, "description": s.description, "unit": s.unit, "min": s.min,
                    "max": s.max, "choices": list(s.choices), "default": s.default}
                   for s in specs.values()]
            for node, specs in ENGINEERING_SPECS.items()}


def planner_fields_config() -> list[dict[str, Any]]:
    """The planner form's fields, described by the contract's specs (labels, units, limits)."""
    out = []
    for name in PLANNER_FIELDS:
        spec = PLANNER_SPECS[name]
        out.append({"name": name, "title": title_of(name), "description": spec.description, "unit": spec.unit,
                    "min": spec.min, "max": spec.max, "choices": list(spec.choices),
                    "default": spec.default})
    return out


def blow_rate_per_min(blows: Sequence[BlowReport], window: int = RATE_WINDOW_BLOWS) -> float | None:
    """Blows per minute over the newest ``window`` blows (None with fewer than two)."""
    recent = list(blows)[-window:]
    if len(recent) < 2:
        return None
    span_s = recent[-1].sample_time_s - recent[0].sample_time_s
    return 60.0 * (len(recent) - 1) / span_s if span_s > 0.0 else None


def forge_progress(start_height_m: float | None, target_height_m: float | None,
                   current_height_m: float | None) -> float | None:
    """Share of the way from the start height down to the target, 0-1 (None if unknown)."""
    if start_height_m is None or target_height_m is None or current_height_m is None:
        return None
    total = start_height_m - target_height_m
    if total <= 0.0:
        return 1.0 if current_height_m <= target_height_m else None
    return min(max((start_height_m - current_height_m) / total, 0.0), 1.0)


def blow_row(blow: BlowReport) -> dict[str, float | None]:
    """The blow's labelled values and its energy error (None without a requested energy)."""
    row: dict[str, float | None] = dict(zip(BlowReport.labels(), blow.values()))
    requested = blow.requested_energy_j
    row[ENERGY_ERROR_KEY] = (100.0 * (blow.delivered_energy_j - requested) / requested
                             if requested > 0.0 else None)
    return row


# Blows the page's table holds (the newest); the CSV download has every one.
BLOW_ROWS_SHOWN = 200


def blows_message(blows: Sequence[BlowReport], planner: Mapping[str, Any]) -> dict[str, Any]:
    current = blows[-1].workpiece_height_m if blows else planner.get("workpiece_height_m")
    return {"type": "blows", "rows": [blow_row(b) for b in list(blows)[-BLOW_ROWS_SHOWN:]],
            "count": len(blows),
            "rate_per_min": blow_rate_per_min(blows),
            "progress": forge_progress(planner.get("workpiece_height_m"),
                                       planner.get("target_height_m"), current),
            "workpiece_height_m": current}


def blow_log_csv(blows: Iterable[BlowReport]) -> str:
    """The blow log as CSV, one row per blow, columns named by the contract's labels."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(BlowReport.labels())
    for blow in blows:
        writer.writerow([repr(v) if isinstance(v, float) else v for v in blow.values()])
    return buffer.getvalue()


# Fields of the records (RecordsReader's dicts) that are wall-clock times, s since the epoch:
# the page shows them as date and time (a blow's time_s is the cell's sample clock, the wall
# clock on the realtime cell; a simulated one shows as seconds).
RECORD_CLOCK_FIELDS = ("stamp_s", "time_s", "recorded_s", "started_s", "ended_s")


def record_columns(rows: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Title, unit and whether it is a clock, for every field of ``rows`` (the Jobs and
    Audit views' column heads, by the contract's naming rule as the blow log's)."""
    columns: dict[str, dict[str, Any]] = {}
    for row in rows:
        for key in row:
            if key not in columns:
                clock = key in RECORD_CLOCK_FIELDS
                columns[key] = {"title": title_of(key), "unit": "" if clock else unit_of(key), "clock": clock}
    return columns


def job_blows_csv(job: Mapping[str, Any]) -> str:
    """One job's blows from the records (RecordsReader.job) as CSV: a column per field the
    records give, in their order; floats in full, a missing value empty."""
    blows = list(job.get("blows") or [])
    columns: list[str] = []
    for blow in blows:
        columns += [key for key in blow if key not in columns]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for blow in blows:
        writer.writerow(["" if blow.get(k) is None else repr(blow[k]) if isinstance(blow[k], float)
                         else blow[k] for k in columns])
    return buffer.getvalue()


def diagnostics_rows(statuses: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Every node's newest DiagnosticStatus as name, level name and message, by name."""
    return [{"name": name, "level": LEVEL_NAMES.get(level_of(s), "?"), "message": s.message,
             "values": {kv.key: kv.value for kv in s.values}}
            for name, s in sorted(statuses.items())]


class SampleBatcher:
    """Controller status samples gathered between two pushes to the page."""

    SERIES = ("t", "ram", "ref", "ma", "servo")

    def __init__(self) -> None:
        self.latest: ControllerStatus | None = None
        self.latest_arrival_s: float | None = None
        self.count = 0
        self._series: dict[str, list[float]] = {k: [] for k in self.SERIES}

    def add(self, status: ControllerStatus, arrival_s: float) -> None:
        s = self._series
        s["t"].append(status.sample_time_s)
        s["ram"].append(status.measured_m)
        s["ref"].append(status.reference_m)
        s["ma"].append(status.output_ma)
        s["servo"].append(status.servo_measured_m)
        self.latest, self.latest_arrival_s = status, arrival_s
        self.count += 1

    def take(self) -> dict[str, list[float]]:
        """The samples since the last take, rounded to what a plot shows (um, uA, us)."""
        s, self._series = self._series, {k: [] for k in self.SERIES}
        return {"t": [round(v, 6) for v in s["t"]],
                "ram": [round(v, 6) for v in s["ram"]],
                "ref": [round(v, 6) for v in s["ref"]],
                "ma": [round(v, 3) for v in s["ma"]],
                "servo": [round(v, 7) for v in s["servo"]]}

    def status_age_s(self, now_s: float) -> float | None:
        return None if self.latest_arrival_s is None else now_s - self.latest_arrival_s


def tick_message(batcher: SampleBatcher, now_s: float, status_timeout_s: float,
                 safety: str | None, wall_s: float | None = None) -> dict[str, Any]:
    """One push: the new samples and the controller's state (stale when status stopped).

    ``now_s`` is on the clock of the batcher's arrival times; ``wall_s`` is when it was sent.
    """
    latest = batcher.latest
    age_s = batcher.status_age_s(now_s)
    state = None
    if latest is not None:
        state = {"armed": latest.armed, "estop": latest.estop_latched, "mode": latest.mode,
                 "ram_m": latest.measured_m, "reference_m": latest.reference_m,
                 "valve_ma": latest.output_ma, "servo_m": latest.servo_measured_m,
                 "sample_time_s": latest.sample_time_s}
    return {"type": "tick", "sent_s": wall_s, "samples": batcher.take(), "state": state,
            "status_age_s": age_s,
            "stale": age_s is None or age_s > status_timeout_s,
            "safety": safety}


def config_message(history_s: float, status_timeout_s: float) -> dict[str, Any]:
    """What the page needs before the first sample: fields, axis ranges, labels, limits."""
    return {"type": "config", "history_s": history_s, "status_timeout_s": status_timeout_s,
            "planner_fields": planner_fields_config(), "controller_modes": list(CONTROLLER_MODES),
            "parameters": engineering_config(),
            "blow_columns": blow_columns(),
            "ram_range_m": [RAM_HEIGHT_MIN_M, RAM_HEIGHT_MAX_M],
            "servo_range_m": [-SERVO_STROKE_M, SERVO_STROKE_M],
            "valve_range_ma": [VALVE_CURRENT_MIN_MA, VALVE_CURRENT_MAX_MA]}


def now_wall_s() -> float:
    """Wall time (s since the epoch): the realtime cell's stamps are on this clock, and so
    is the browser's, so the page can tell how far behind the cell it is."""
    return time.time()
