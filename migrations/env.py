"""Alembic environment for graspdb.

Run programmatically by ``graspdb.store.db.upgrade`` (which passes an open
connection in ``config.attributes['connection']``) or by the ``alembic`` CLI
with ``-x url=...``. SQLite needs batch mode for ALTERs.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import create_engine

from graspdb.store.models import Base

config = context.config
target_metadata = Base.metadata


def _configure(connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        render_as_batch=True,
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()


connection = config.attributes.get("connection")
if connection is not None:
    _configure(connection)
else:
    url = context.get_x_argument(as_dictionary=True).get("url") or config.get_main_option(
        "sqlalchemy.url"
    )
    engine = create_engine(url)
    with engine.connect() as conn:
        if engine.dialect.name == "sqlite":
            # Batch migrations rebuild tables; with foreign keys on, dropping the old
            # table would cascade-delete dependent rows (see graspdb.store.db.migrate).
            conn.exec_driver_sql("PRAGMA foreign_keys=OFF")
            conn.commit()
        _configure(conn)
