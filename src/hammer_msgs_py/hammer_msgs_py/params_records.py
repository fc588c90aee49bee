"""Parameters of the records node (``records``): the database it writes the forging records to,
and how it rides out a database that cannot be reached (docs/RECORDS.md).

``url`` defaults to "": :func:`records_url` resolves it when the node starts
($HAMMER_RECORDS_URL, else a SQLite file under the XDG state directory), so the default does
not name one machine's home.
"""
from __future__ import annotations

from typing import Any, Mapping

from hammer_msgs_py.names import Nodes
from hammer_msgs_py.parameters import ParamSpec, register
from hammer_msgs_py.records_messages import default_records_url

# Rows held in memory while the database cannot be reached: at a blow a second, close to
# three hours of forging (a row is at most a 16 kB message; a blow's is about 200 bytes).
DEFAULT_BUFFER_ROWS = 10_000


def _printable(value: str) -> str | None:
    return None if value.isprintable() else "expected printable text (no control characters)"


def records_url(values: Mapping[str, Any]) -> str:
    """The database the records node's parameter ``values`` name ("": the default one)."""
    return values["url"] or default_records_url()


RECORDS_PARAMS = register(Nodes.RECORDS, (
    ParamSpec("url", "", "SQLAlchemy URL of the records database (sqlite:///PATH or "
              "postgresql+psycopg://USER@HOST/DB); \"\": $HAMMER_RECORDS_URL, else "
              "sqlite:///$XDG_STATE_HOME (or ~/.local/state)/forging-cell/records.db",
              check=_printable, read_only=True),
    ParamSpec("buffer_rows", DEFAULT_BUFFER_ROWS,
              "rows held in memory while the database cannot be reached (beyond: dropped, and counted)",
              min=1, max=1_000_000, read_only=True),
    ParamSpec("retry_period_s", 2.0, "how often an unreachable database is tried again", "s",
              min=0.1, max=600.0, read_only=True),
    ParamSpec("diagnostics_period_s", 1.0, "period of the /diagnostics report", "s",
              min=0.05, max=60.0, read_only=True),
))
