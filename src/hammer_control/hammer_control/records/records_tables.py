"""The records as text tables, for ``cellctl jobs`` and ``cellctl job ID``, laid out as the
operator's page's Jobs view shows them (hmi/static/hmi.js): every field of RecordsReader's
dicts in the order it gives them (lists apart: a job's blows and events are tables of their
own), each titled and formatted by its column (title, unit, whether it is a clock), which the
caller takes from the page's own rule (hmi.page_model.record_columns).  No ROS, no database.
"""
from __future__ import annotations

import json
import time
from typing import Any, Mapping, Sequence

Columns = Mapping[str, Mapping[str, Any]]  # field -> {"title", "unit", "clock"}
CLOCK_AFTER_S = 1e8  # a clock field beyond this is a date (a simulated clock's seconds are not)


def columns_of(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Every field of ``rows``, in the order first seen, lists left out (as the page does)."""
    keys: list[str] = []
    for row in rows:
        keys += [k for k, v in row.items() if k not in keys and not isinstance(v, list)]
    return keys


def title_text(columns: Columns, key: str) -> str:
    column = columns.get(key)
    if column is None:
        return key.replace("_", " ")
    return f"{column['title']} ({column['unit']})" if column.get("unit") else str(column["title"])


def cell_text(columns: Columns, key: str, value: Any) -> str:
    """A field's value as the page writes it: nothing for none, a clock as local date and
    time, a whole number as such, any other number to six significant digits, an object as
    JSON."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        column = columns.get(key) or {}
        if column.get("clock") and value > CLOCK_AFTER_S:
            return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(value))
        if float(value).is_integer() and abs(value) < 1e21:
            return str(int(value))
        return f"{value:.6g}"
    if isinstance(value, (dict, list)):
        return json.dumps(value, separators=(",", ":"))
    return str(value)


def table_text(rows: Sequence[Mapping[str, Any]], columns: Columns) -> str:
    """``rows`` as aligned text: the titles, then one line per row."""
    keys = columns_of(rows)
    lines = [[title_text(columns, k) for k in keys],
             *([cell_text(columns, k, row.get(k)) for k in keys] for row in rows)]
    widths = [max(len(line[i]) for line in lines) for i in range(len(keys))]
    return "\n".join("  ".join(text.ljust(width) for text, width in zip(line, widths)).rstrip()
                     for line in lines)


def jobs_text(jobs: Sequence[Mapping[str, Any]], columns: Columns) -> str:
    """The Jobs view's table of past jobs (RecordsReader.jobs)."""
    return table_text(jobs, columns) if jobs else "no jobs recorded"


def job_text(job: Mapping[str, Any], columns: Columns) -> str:
    """One job (RecordsReader.job) as the page shows it: its fields one a line, then its
    blows, then its events on the way."""
    fields = [(title_text(columns, k), cell_text(columns, k, v)) for k, v in job.items()
              if k not in ("blows", "events")]
    width = max(len(title) for title, _ in fields)
    parts = [f"{title.ljust(width)}  {text}".rstrip() for title, text in fields]
    for name in ("blows", "events"):
        rows = job.get(name) or []
        parts.append(f"\n{name} ({len(rows)}):")
        parts.append(table_text(rows, columns) if rows else "none")
    return "\n".join(parts)
