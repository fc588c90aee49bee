"""Parameters of the operator's page (``hmi``): where it is served and how often it is fed,
who may log in (the accounts file), TLS, and the records database its Jobs view reads.

The page reaches the cell only through the contract (the services, planner parameters and
topics of this package), so what it can do is what ``cellctl`` or the ROS CLI can do.
The file and URL parameters default to "": a per-user place, resolved when the node starts
(:func:`accounts_file`, :func:`records_url`), so the defaults do not name one machine's home.
"""
from __future__ import annotations

import ipaddress
import os
from pathlib import Path
from typing import Any, Mapping

from hammer_msgs_py.names import Nodes
from hammer_msgs_py.parameters import ParamSpec, register
from hammer_msgs_py.records_messages import default_records_url

ACCOUNTS_RELATIVE = Path("forging-cell") / "accounts.json"  # under the XDG config directory


def _ip_address(value: str) -> str | None:
    try:
        ipaddress.ip_address(value)
    except ValueError:
        return "expected an IP address such as 127.0.0.1 (localhost only) or 0.0.0.0 (every interface)"
    return None


def _printable(value: str) -> str | None:
    return None if value.isprintable() else "expected printable text (no control characters)"


def default_accounts_file() -> str:
    """``$XDG_CONFIG_HOME/forging-cell/accounts.json`` (``~/.config`` when that is unset or
    not absolute, as the XDG base directory rules say): where the page and ``hmi_accounts``
    look unless told otherwise."""
    config = os.environ.get("XDG_CONFIG_HOME", "")
    base = Path(config) if config and Path(config).is_absolute() else Path.home() / ".config"
    return str(base / ACCOUNTS_RELATIVE)


def accounts_file(values: Mapping[str, Any]) -> str:
    """The accounts file the hmi's parameter ``values`` name ("": the default place)."""
    return values["accounts_file"] or default_accounts_file()


def records_url(values: Mapping[str, Any]) -> str:
    """The records database the hmi's parameter ``values`` name ("": the default one)."""
    return values["records_url"] or default_records_url()


HMI_PARAMS = register(Nodes.HMI, (
    ParamSpec("bind_address", "127.0.0.1",
              "address the page is served on (127.0.0.1: this machine only; 0.0.0.0: every interface)",
              check=_ip_address, read_only=True),
    ParamSpec("port", 8080, "TCP port of the page (0 = any free port, reported in /diagnostics as url)",
              min=0, max=65535, read_only=True),
    ParamSpec("push_period_s", 0.05, "how often new samples, state and diagnostics are pushed to the page",
              "s", min=0.01, max=1.0, read_only=True),
    ParamSpec("history_s", 10.0, "time span the page's plots show", "s", min=1.0, max=120.0,
              read_only=True),
    ParamSpec("status_timeout_s", 0.5,
              "no controller status for longer than this: the page shows the data as stale (wall clock)",
              "s", min=0.01, max=60.0),
    ParamSpec("diagnostics_period_s", 1.0, "period of the /diagnostics report", "s",
              min=0.05, max=60.0, read_only=True),
    ParamSpec("accounts_file", "",
              "accounts who may log in (hmi_accounts manages it); \"\": "
              "$XDG_CONFIG_HOME (or ~/.config)/forging-cell/accounts.json. No account: the page is "
              "open on loopback and refuses to start on any other address",
              check=_printable, read_only=True),
    ParamSpec("tls_certificate", "", "PEM certificate (chain) to serve the page over TLS (https); "
              "with tls_key, both or neither", check=_printable, read_only=True),
    ParamSpec("tls_key", "", "PEM private key of tls_certificate", check=_printable, read_only=True),
    ParamSpec("records_url", "", "records database the Jobs view reads; \"\": $HAMMER_RECORDS_URL, "
              "else the records node's default SQLite file", check=_printable, read_only=True),
))
