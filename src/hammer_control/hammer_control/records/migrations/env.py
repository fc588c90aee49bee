"""Alembic's environment for the records database.

records_store.migrate() runs it with an open connection in ``config.attributes["connection"]``
(the records node does at start, and ``python -m hammer_control.records.records_store migrate URL``
by hand); alembic's own command line may pass the database as ``-x url=URL``.  docs/RECORDS.md,
"Migrations".
"""
from __future__ import annotations

from alembic import context
from sqlalchemy import create_engine
from sqlalchemy.engine import Connection

from hammer_control.records.records_schema import Base

config = context.config


def _run(connection: Connection) -> None:
    # SQLite alters a table by copying it (batch mode); PostgreSQL alters in place.
    context.configure(connection=connection, target_metadata=Base.metadata,
                      render_as_batch=connection.dialect.name == "sqlite")
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    url = context.get_x_argument(as_dictionary=True).get("url") or config.get_main_option("sqlalchemy.url")
    if not url:
        raise SystemExit("no database: -x url=URL")
    with create_engine(url).connect() as own:
        _run(own)


def run_migrations_offline() -> None:
    """The SQL the migrations would run (``alembic upgrade head --sql``), for a DBA to read."""
    context.configure(url=context.get_x_argument(as_dictionary=True).get("url")
                      or config.get_main_option("sqlalchemy.url"),
                      target_metadata=Base.metadata, literal_binds=True)
    with context.begin_transaction():
        context.run_migrations()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
