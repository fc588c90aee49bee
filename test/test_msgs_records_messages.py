"""The records' messages (JobEvent on /hammer/planner/jobs, AuditEntry on /hammer/audit):
what they carry round-trips through a std_msgs/msg/String, and anything malformed is
refused with a ContractError naming the field."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from hammer_msgs_py import contract
from hammer_msgs_py.errors import ContractError
from hammer_msgs_py.names import Topics
from hammer_msgs_py.params_planner import PLANNER_PARAMS
from hammer_msgs_py.records_messages import (MAX_MESSAGE_BYTES, RECORDS_URL_ENV, AuditEntry, JobEvent,
                                             default_records_url, new_job_id)


def started(**changes) -> JobEvent:
    fields = dict(job_id="0123456789abcdef0123456789abcdef", event="started", stamp_s=1.7e9,
                  program="forge_to_pass", parameters={"energy_j": 12000.0, "blow_count": 0,
                                                       "program": "forge_to_pass", "flag": True},
                  part_id="P-0042", steel="42CrMo4", start_height_m=0.18, target_height_m=0.15,
                  outcome="", reason="")
    fields.update(changes)
    return JobEvent(**fields)


def audit(**changes) -> AuditEntry:
    fields = dict(stamp_s=1.7e9, source="hmi:anna", command="set_parameters",
                  arguments={"energy_j": 9000.0, "names": ["a", "b"], "nested": {"x": None}},
                  result="accepted", reason="")
    fields.update(changes)
    return AuditEntry(**fields)


def test_a_job_event_and_an_audit_entry_round_trip_through_a_string_message():
    event = started()
    assert JobEvent.from_msg(event.to_msg()) == event
    ended = event.ended(1.7e9 + 30.0, "completed", "target reached")
    back = JobEvent.from_json(ended.to_json())
    assert (back.event, back.outcome, back.reason, back.job_id) == ("ended", "completed", "target reached",
                                                                   event.job_id)
    assert JobEvent.from_json(started(target_height_m=None).to_json()).target_height_m is None
    entry = audit()
    assert AuditEntry.from_msg(entry.to_msg()) == entry
    assert AuditEntry.from_json(audit(result="refused", reason="not armed\nsecond line").to_json()).reason \
        == "not armed\nsecond line"


def test_the_contract_lists_both_topics_as_json_strings_on_the_event_profile():
    for name, adapter in ((Topics.JOBS, JobEvent), (Topics.AUDIT, AuditEntry)):
        spec = contract.topic(name)
        assert (spec.type, spec.qos, spec.adapter) == ("std_msgs/msg/String", "event", adapter)
        assert "records" in spec.subscribers
    assert Topics.JOBS == "/hammer/planner/jobs" and Topics.AUDIT == "/hammer/audit"


def test_a_new_job_id_is_32_hex_digits_and_fresh():
    ids = {new_job_id() for _ in range(100)}
    assert len(ids) == 100
    for job_id in ids:
        started(job_id=job_id).validate()


@pytest.mark.parametrize("text, field", [
    ("not json", "JobEvent"),
    ("[1, 2]", "JobEvent"),
    ('"a string"', "JobEvent"),
    ("", "JobEvent"),
    ("[" * 100_000, "JobEvent"),  # too long
    ("[" * 10_000, "JobEvent"),  # short enough, but deeper than the parser goes
])
def test_text_that_is_no_json_object_is_refused(text, field):
    with pytest.raises(ContractError) as err:
        JobEvent.from_json(text)
    assert err.value.field == field


def test_nan_and_infinity_are_refused_in_the_text_and_on_the_way_out():
    good = json.loads(started().to_json())
    for constant in ("NaN", "Infinity", "-Infinity"):
        text = started().to_json().replace('"stamp_s":1700000000.0', f'"stamp_s":{constant}')
        assert constant in text
        with pytest.raises(ContractError, match="NaN and infinity"):
            JobEvent.from_json(text)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ContractError, match="stamp_s"):
            started(stamp_s=bad).to_msg()
        with pytest.raises(ContractError, match="energy_j"):
            started(parameters={"energy_j": bad}).to_json()
        with pytest.raises(ContractError, match="arguments"):
            audit(arguments={"x": [1.0, bad]}).to_json()
    assert JobEvent.from_dict(good) == started()
    huge = started().to_json().replace('"blow_count":0', '"blow_count":' + "9" * 400)
    with pytest.raises(ContractError, match="finite"):
        JobEvent.from_json(huge)


def test_missing_and_extra_fields_are_refused_by_name():
    obj = json.loads(started().to_json())
    del obj["steel"]
    with pytest.raises(ContractError, match="missing") as err:
        JobEvent.from_dict(obj)
    assert err.value.field == "JobEvent.steel"
    obj = json.loads(audit().to_json())
    obj["user"] = "anna"
    with pytest.raises(ContractError, match="not a field") as err:
        AuditEntry.from_json(json.dumps(obj))
    assert err.value.field == "AuditEntry.user"


@pytest.mark.parametrize("changes, field", [
    ({"job_id": "0123"}, "job_id"),
    ({"job_id": "0123456789ABCDEF0123456789ABCDEF"}, "job_id"),
    ({"job_id": 12}, "job_id"),
    ({"event": "paused"}, "event"),
    ({"stamp_s": "now"}, "stamp_s"),
    ({"stamp_s": True}, "stamp_s"),
    ({"stamp_s": -1.0}, "stamp_s"),
    ({"program": ""}, "program"),
    ({"program": 3}, "program"),
    ({"parameters": []}, "parameters"),
    ({"parameters": {"energy_j": [1.0]}}, "parameters.energy_j"),
    ({"parameters": {"energy_j": None}}, "parameters.energy_j"),
    ({"parameters": {"": 1.0}}, "parameters.<key>"),
    ({"part_id": "x" * 65}, "part_id"),
    ({"part_id": "P\n42"}, "part_id"),
    ({"steel": "\x00"}, "steel"),
    ({"steel": 42}, "steel"),
    ({"start_height_m": 1.5}, "start_height_m"),
    ({"start_height_m": None}, "start_height_m"),
    ({"target_height_m": -0.1}, "target_height_m"),
    ({"target_height_m": "0.1"}, "target_height_m"),
    ({"outcome": "completed"}, "outcome"),  # a started job has no outcome yet
    ({"event": "ended", "outcome": ""}, "outcome"),
    ({"event": "ended", "outcome": "exploded"}, "outcome"),
    ({"reason": "x" * 1001}, "reason"),
    ({"reason": None}, "reason"),
])
def test_a_bad_job_event_field_is_refused_by_name(changes, field):
    with pytest.raises(ContractError) as err:
        started(**changes).to_json()
    assert err.value.field == f"JobEvent.{field}"
    # The same fields arriving in a message are refused the same way.
    obj = json.loads(started().to_json())
    obj.update(changes)
    with pytest.raises(ContractError) as err:
        JobEvent.from_json(json.dumps(obj))
    assert err.value.field == f"JobEvent.{field}"


@pytest.mark.parametrize("changes, field", [
    ({"source": ""}, "source"),
    ({"source": "hmi:"}, "source"),
    ({"source": "s" * 129}, "source"),
    ({"command": "c" * 129}, "command"),
    ({"command": "arm\tnow"}, "command"),
    ({"arguments": "energy_j=1"}, "arguments"),
    ({"arguments": {"deep": [[[[[[[[[[1]]]]]]]]]]}}, "arguments.deep[0][0][0][0][0][0][0]"),
    ({"result": "maybe"}, "result"),
    ({"reason": 7}, "reason"),
])
def test_a_bad_audit_field_is_refused_by_name(changes, field):
    with pytest.raises(ContractError) as err:
        audit(**changes).to_json()
    assert err.value.field == f"AuditEntry.{field}"


def test_labels_at_their_limits_are_accepted():
    started(part_id="p" * 64, steel="", reason="r" * 1000).to_json()
    audit(source="controller", command="c" * 128).to_json()


def test_a_whole_message_over_16_kb_is_refused_both_ways():
    big = audit(arguments={f"k{i}": "v" * 900 for i in range(20)})
    with pytest.raises(ContractError, match="bytes"):
        big.to_msg()
    text = json.dumps(big.to_dict())
    assert len(text) > MAX_MESSAGE_BYTES
    with pytest.raises(ContractError, match="bytes"):
        AuditEntry.from_json(text)
    with pytest.raises(ContractError):
        AuditEntry.from_json(text.encode())


def test_the_planner_parameters_part_id_and_steel_take_printable_labels_only():
    specs = {spec.name: spec for spec in PLANNER_PARAMS}
    for name in ("part_id", "steel"):
        assert specs[name].default == ""
        assert specs[name].validate("S355 J2") == "S355 J2"
        for bad in ("x" * 65, "a\nb", 3):
            with pytest.raises(ContractError):
                specs[name].validate(bad)


def test_the_default_records_url(monkeypatch, tmp_path):
    monkeypatch.setenv(RECORDS_URL_ENV, "postgresql+psycopg://u@h/db")
    assert default_records_url() == "postgresql+psycopg://u@h/db"
    monkeypatch.delenv(RECORDS_URL_ENV)
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    assert default_records_url() == f"sqlite:///{tmp_path}/forging-cell/records.db"
    monkeypatch.setenv("XDG_STATE_HOME", "relative/dir")  # not absolute: ignored, as XDG says
    monkeypatch.setenv("HOME", str(tmp_path))
    assert default_records_url() == f"sqlite:///{tmp_path}/.local/state/forging-cell/records.db"


def test_the_module_loads_without_ros():
    import subprocess
    code = ("import sys; import hammer_msgs_py.records_messages; "
            "sys.exit(any(m.split('.')[0] in ('rclpy', 'std_msgs') for m in sys.modules))")
    src = Path(__file__).resolve().parents[1] / "src" / "hammer_msgs_py"
    assert subprocess.run([sys.executable, "-c", code], env={"PYTHONPATH": str(src)}).returncode == 0
