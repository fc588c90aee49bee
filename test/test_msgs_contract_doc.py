"""docs/INTERFACES.md and the code's contract agree; no name is spelled twice."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from hammer_msgs_py import contract, names

ROOT = Path(__file__).resolve().parents[1]


def test_interfaces_doc_matches_code():
    from hammer_msgs_py.docgen import render

    doc = (ROOT / "docs" / "INTERFACES.md").read_text()
    assert doc == render(), "docs/INTERFACES.md is stale: python -m hammer_msgs_py.docgen docs/INTERFACES.md"


def test_every_topic_and_service_in_contract_table():
    topic_names = {t.name for t in contract.TOPICS}
    declared = {v for k, v in vars(names.Topics).items() if not k.startswith("_")}
    assert declared == topic_names
    service_names = {s.name for s in contract.SERVICES}
    declared = {v for k, v in vars(names.Services).items() if not k.startswith("_")}
    assert declared == service_names


def test_no_topic_or_service_name_spelled_outside_the_contract():
    spelled = [t.name for t in contract.TOPICS if t.name.startswith(names.NAMESPACE)]
    spelled += [s.name for s in contract.SERVICES]
    offenders = []
    for path in (ROOT / "src").rglob("*.py"):
        if "hammer_msgs_py" in path.parts:
            continue
        text = path.read_text()
        for name in spelled:
            if re.search(rf"['\"]{re.escape(name)}['\"]", text):
                offenders.append(f"{path.relative_to(ROOT)}: {name}")
    assert offenders == []


def test_two_runs_get_different_domains():
    """A second test process on this machine claims a different ROS domain than this one."""
    code = ("import sys; sys.path.insert(0, 'src/hammer_msgs_py');"
            "from hammer_msgs_py.runtime import claim_free_domain; print(claim_free_domain())")
    env = {k: v for k, v in os.environ.items() if k != "HAMMER_TEST_DOMAIN"}
    other = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                           text=True, check=True).stdout.strip()
    assert int(other) != int(os.environ["ROS_DOMAIN_ID"])
