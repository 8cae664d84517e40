"""Opening a graspdb database: URL resolution, SQLite pragmas, schema version guard.

The schema is owned by the Alembic migrations in ``migrations/``. A new database
is created by running them to head; an older one must be migrated explicitly
(``graspdb db upgrade``); a newer one (written by a later graspdb) is refused.
"""

from __future__ import annotations

import functools
import os
import re
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from sqlalchemy import create_engine, event, inspect, text
from sqlalchemy.engine import URL, Engine
from sqlalchemy.exc import DatabaseError, OperationalError
from sqlalchemy.orm import Session, sessionmaker

from graspdb import tolerances as tol
from graspdb.errors import DatabaseLockedError, SchemaError

DEFAULT_URL = "sqlite:///graspdb.sqlite"
ENV_VAR = "GRASPDB_DB"


def resolve_url(db: str | os.PathLike | None) -> str:
    """The database URL: ``db`` (a URL or a file path), else $GRASPDB_DB, else ./graspdb.sqlite."""
    value = str(db) if db else os.environ.get(ENV_VAR) or DEFAULT_URL
    if "://" not in value:  # a plain path, quoted: a '%', '?' or '#' in it is part of its name
        path = str(Path(value).expanduser())
        value = URL.create("sqlite", database=path).render_as_string(hide_password=False)
    return value


def _sqlite_pragmas(dbapi_conn, _record) -> None:
    cur = dbapi_conn.cursor()
    # SQLite enforces foreign keys only when asked, per connection.
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute(f"PRAGMA busy_timeout={int(tol.SQLITE_BUSY_TIMEOUT * 1000)}")
    # 64 MiB of page cache (default 2 MiB): a build's inserts update indexes of tables
    # larger than that (a 40-part catalogue's grasp links: 300k rows, 40 MB)
    cur.execute(f"PRAGMA cache_size=-{int(tol.SQLITE_CACHE_KIB)}")
    cur.close()


def make_engine(url: str) -> Engine:
    """An engine with foreign keys on. A file that is not a SQLite database raises
    SchemaError here; nothing is written to it (``use_wal`` switches the journal once
    the schema is known to be ours)."""
    engine = create_engine(url)
    if engine.dialect.name == "sqlite":
        event.listen(engine, "connect", _sqlite_pragmas)
        if _is_file(engine):
            try:
                with engine.connect() as conn:
                    conn.exec_driver_sql("PRAGMA schema_version").scalar()  # reads the header
            except DatabaseError as exc:
                why = _first_line(exc)
                if "locked" in why or "busy" in why:  # a writer held it past the timeout
                    raise DatabaseLockedError(
                        f"{engine.url.database} stayed locked by another writer for "
                        f"{tol.SQLITE_BUSY_TIMEOUT:g} s ({why}): try again when it is done"
                    ) from None
                raise SchemaError(
                    f"{engine.url.database} is not a SQLite database ({why})"
                ) from None
    return engine


def _is_file(engine: Engine) -> bool:
    return engine.dialect.name == "sqlite" and engine.url.database not in (None, "", ":memory:")


def use_wal(engine: Engine) -> None:
    """Switch a SQLite file to the WAL journal (readers keep answering while a build
    writes). A database refused for its schema is never switched: it is left as it was."""
    if _is_file(engine):
        with engine.connect() as conn:
            conn.exec_driver_sql("PRAGMA journal_mode=WAL")


def _first_line(exc: Exception) -> str:
    msg = str(getattr(exc, "orig", exc)) or type(exc).__name__
    return msg.splitlines()[0]


def _alembic_config(engine: Engine):
    from alembic.config import Config

    import migrations

    cfg = Config()
    options = {
        "script_location": str(Path(migrations.__file__).parent),
        "sqlalchemy.url": engine.url.render_as_string(hide_password=False),
    }
    for key, value in options.items():
        # Alembic keeps its options in a configparser, which reads '%' as interpolation; a
        # URL quotes a '%' or ',' of a file name as '%25', '%2C': each '%' is doubled.
        cfg.set_main_option(key, value.replace("%", "%%"))
    return cfg


_REVISION = re.compile(r"""^(down_revision|revision)\s*=\s*(?:"([^"]*)"|'([^']*)'|None)""", re.M)


@functools.lru_cache(maxsize=1)
def _revisions() -> tuple[tuple[str, ...], str]:
    """The migration chain from the files' ``revision`` / ``down_revision`` lines.

    Read as text (not through Alembic, whose import costs a planning query 0.15-0.4 s);
    ``tests/test_migrations.py`` checks that this agrees with Alembic.
    """
    import migrations

    parent: dict[str, str | None] = {}
    for path in sorted((Path(migrations.__file__).parent / "versions").glob("*.py")):
        found = {m[0]: (m[1] or m[2] or None) for m in _REVISION.findall(path.read_text())}
        if "revision" in found:
            parent[found["revision"]] = found.get("down_revision")
    heads = set(parent) - {p for p in parent.values() if p}
    if len(heads) != 1:
        raise SchemaError(f"the migrations have {len(heads)} heads ({sorted(heads)}), not one")
    return tuple(parent), heads.pop()


def known_revisions(engine: Engine | None = None) -> tuple[list[str], str]:
    """(all revision ids this code knows, the head revision)."""
    known, head = _revisions()
    return list(known), head


def current_revision(engine: Engine) -> str | None:
    """The database's Alembic revision, None for an empty database.

    Raises SchemaError for a file that is not a database, or a database that has
    tables but is not graspdb's.
    """
    try:
        with engine.connect() as conn:
            tables = inspect(conn).get_table_names()
            if "alembic_version" not in tables:
                if tables:
                    raise SchemaError(
                        f"{engine.url.database or engine.url} is not a graspdb database "
                        f"(it has tables {', '.join(sorted(tables)[:5])} but no alembic_version)"
                    )
                return None
            rows = conn.execute(text("SELECT version_num FROM alembic_version")).all()
    except (DatabaseError, OperationalError) as exc:
        raise SchemaError(f"cannot read the database: {_first_line(exc)}") from None
    return rows[0][0] if rows else None


def upgrade(engine: Engine) -> tuple[str | None, str]:
    """Migrate the database to the head revision. Returns (from revision, to revision)."""
    from alembic import command

    before = current_revision(engine)
    known, head = known_revisions(engine)
    if before is not None and before not in known:
        raise _newer(before, head)
    migrate(engine, command.upgrade, "head")
    use_wal(engine)
    return before, head


def migrate(engine: Engine, step, revision: str) -> None:
    """Run an Alembic command (``command.upgrade`` / ``downgrade``) in one transaction.

    On SQLite, batch migrations rebuild a table (create, copy, drop, rename); with
    foreign keys on, dropping the old table would cascade-delete every dependent row.
    So foreign keys are off while migrating (the pragma only works outside a
    transaction) and checked before the commit.
    """
    cfg = _alembic_config(engine)
    sqlite = engine.dialect.name == "sqlite"
    with engine.connect() as conn:
        if sqlite:
            conn.exec_driver_sql("PRAGMA foreign_keys=OFF")
            conn.commit()  # end SQLAlchemy's autobegun transaction before our own
        try:
            with conn.begin():
                cfg.attributes["connection"] = conn
                step(cfg, revision)
                if sqlite:
                    bad = conn.exec_driver_sql("PRAGMA foreign_key_check").all()
                    if bad:
                        raise SchemaError(
                            f"migration to {revision} left {len(bad)} dangling references "
                            f"(first in table {bad[0][0]}); nothing was changed"
                        )
        finally:
            if sqlite:
                conn.rollback()  # nothing pending after a commit; after an error, undone
                conn.exec_driver_sql("PRAGMA foreign_keys=ON")
                conn.commit()


def _newer(rev: str, head: str) -> SchemaError:
    return SchemaError(
        f"the database schema ({rev}) is newer than this graspdb knows (head {head}): "
        "upgrade graspdb to use it"
    )


def check_schema(engine: Engine, create: bool) -> None:
    """Ensure the database is at the head revision.

    An empty database is created when ``create``; an older one is refused with
    the command that migrates it; a newer one is refused.
    """
    rev = current_revision(engine)
    known, head = known_revisions(engine)
    if rev == head:
        return
    if rev is None:
        if not create:
            raise SchemaError(
                f"{engine.url.database or engine.url} is empty: build parts first "
                "(graspdb build MESH...)"
            )
        upgrade(engine)
        return
    if rev not in known:
        raise _newer(rev, head)
    raise SchemaError(
        f"the database schema ({rev}) is older than this graspdb's ({head}): "
        "run 'graspdb db upgrade' to migrate it"
    )


def fetch_rows(session: Session, stmt) -> list[tuple]:
    """All rows of a Core ``select`` as plain tuples, read through the sqlite3 cursor.

    For the bulk reads of the online path (grasps, placement and candidate links: tens
    of thousands of rows), where SQLAlchemy's row processing costs about three times
    the query itself. The statement is still built and compiled by SQLAlchemy, with
    bound parameters (nothing is formatted into the SQL); the columns must need no
    result conversion (numbers, text, blobs). Other drivers take the normal path.
    """
    conn = session.connection()
    raw = conn.connection.driver_connection
    if conn.dialect.name != "sqlite" or conn.dialect.paramstyle != "qmark":
        return [tuple(r) for r in session.execute(stmt).all()]
    comp = stmt.compile(dialect=conn.dialect)
    return raw.execute(str(comp), [comp.params[k] for k in comp.positiontup]).fetchall()


def insert_rows(session: Session, table, columns: Sequence[str], rows: Iterable[Sequence]) -> None:
    """Bulk insert of plain tuples (values in ``columns``' order) into ``table`` (a
    SQLAlchemy Table), through the sqlite3 cursor in the session's transaction.

    For the builder's bulk rows (grasps, placement and candidate links: thousands a
    part), where SQLAlchemy's per-row dict handling costs several times the insert
    itself. The columns must exist in the table and need no bind conversion (numbers,
    text, blobs). Other drivers take the normal path.
    """
    names = list(columns)
    unknown = [c for c in names if c not in table.c]
    if unknown:
        raise ValueError(f"insert_rows: {table.name} has no column {unknown[0]!r}")
    conn = session.connection()
    if conn.dialect.name != "sqlite" or conn.dialect.paramstyle != "qmark":
        session.execute(table.insert(), [dict(zip(names, r, strict=True)) for r in rows])
        return
    cols = ", ".join(f'"{c}"' for c in names)
    marks = ", ".join("?" * len(names))
    raw = conn.connection.driver_connection
    raw.executemany(f'INSERT INTO "{table.name}" ({cols}) VALUES ({marks})', rows)


class Database:
    """An open graspdb database: an engine and a session factory.

    ``create=True`` creates a missing SQLite file (building does); readers pass
    False so that a mistyped path is an error, not a new empty database.
    """

    def __init__(self, db: str | None = None, *, create: bool = False, check: bool = True):
        self.url = resolve_url(db)
        path = _sqlite_path(self.url)
        if path is not None and not create and not path.exists():
            raise SchemaError(f"no database at {path} (build one with 'graspdb build MESH...')")
        if path is not None and create:
            path.parent.mkdir(parents=True, exist_ok=True)
        self.engine = make_engine(self.url)
        if check:
            check_schema(self.engine, create=create)
            use_wal(self.engine)
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)

    @contextmanager
    def session(self) -> Iterator[Session]:
        """A session for reading (no transaction held open longer than the block)."""
        with self._sessions() as s:
            yield s

    @contextmanager
    def transaction(self) -> Iterator[Session]:
        """One transaction: committed at the end of the block, rolled back on any error."""
        with self._sessions() as s, s.begin():
            yield s

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> Database:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _sqlite_path(url: str) -> Path | None:
    if not url.startswith("sqlite"):
        return None
    from sqlalchemy.engine import make_url

    database = make_url(url).database
    if database in (None, "", ":memory:"):
        return None
    return Path(database)
