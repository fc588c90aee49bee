"""The records tests' databases: a SQLite file, and a fresh database on the PostgreSQL server
that `make postgres` (a prerequisite of `make test`) started, whose URL is in
build/postgres-url.  Without that server the PostgreSQL cases skip, except under CI, where
they fail (make test as root always starts it)."""
from __future__ import annotations

import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from conftest import in_ci

ROOT = Path(__file__).resolve().parents[1]
POSTGRES_URL_FILE = ROOT / "build" / "postgres-url"
BACKENDS = ("sqlite", "postgresql")


def postgres_server_url() -> tuple[str | None, str]:
    """(the tests' PostgreSQL URL, "") when its server answers, else (None, why not)."""
    if not POSTGRES_URL_FILE.exists():
        return None, f"no {POSTGRES_URL_FILE.relative_to(ROOT)} (make postgres, as root, starts the server)"
    url = POSTGRES_URL_FILE.read_text().strip()
    engine = create_engine(url, connect_args={"connect_timeout": 5})
    try:
        with engine.connect() as conn:
            conn.execute(text("SELECT 1"))
    except Exception as err:  # noqa: BLE001 - any failure: the server is not there
        return None, f"the PostgreSQL server of {POSTGRES_URL_FILE.name} does not answer: {err}"
    finally:
        engine.dispose()
    return url, ""


def require_postgres() -> str:
    url, reason = postgres_server_url()
    if url is None:
        if in_ci():
            pytest.fail(f"PostgreSQL needed (make test starts it as root): {reason}")
        pytest.skip(reason)
    return url


@contextmanager
def fresh_postgres_database(server_url: str) -> Iterator[str]:
    """A new, empty database on the tests' server for the block; dropped after it."""
    name = f"records_test_{uuid.uuid4().hex[:12]}"
    admin = create_engine(server_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
        yield make_url(server_url).set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


@contextmanager
def fresh_database(backend: str, directory: Path) -> Iterator[str]:
    """The URL of a new, empty records database of ``backend`` (sqlite or postgresql)."""
    if backend == "sqlite":
        yield f"sqlite:///{directory / f'records-{uuid.uuid4().hex[:8]}.db'}"
        return
    with fresh_postgres_database(require_postgres()) as url:
        yield url


@pytest.fixture(params=BACKENDS)
def records_url(request, tmp_path) -> Iterator[str]:
    """A fresh records database URL, once on SQLite and once on PostgreSQL."""
    with fresh_database(request.param, tmp_path) as url:
        yield url
