"""Opening a graspdb database: URL resolution, SQLite pragmas, schema version guard.

The schema is owned by the Alembic migrations in ``migrations/``. A new database
is created by running them to head; an older one must be migrated explicitly
(``graspdb db upgrade``); a newer one (written by a later graspdb) is refused.

A SQLite file opened for reading is checked, and read (``Database.read``, the reads of
``graspdb.store.reads``), through ``sqlite3`` alone; SQLAlchemy is imported when a
session or the engine is first asked for (writers, migrations, the ORM API): its import
is most of a ``graspdb plan`` process's budget (tests/test_online_imports.py).
"""

from __future__ import annotations

import functools
import os
import re
import sqlite3
import threading
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import quote, unquote

import migrations  # the Alembic scripts' folder (an empty package: no Alembic loaded)
from graspdb import tolerances as tol
from graspdb.errors import DatabaseLockedError, ReadOnlyDatabaseError, SchemaError

if TYPE_CHECKING:
    from sqlalchemy.engine import Engine
    from sqlalchemy.orm import Session

DEFAULT_URL = "sqlite:///graspdb.sqlite"
ENV_VAR = "GRASPDB_DB"
# A SQLite file URL without options: its path is read without SQLAlchemy's URL parser.
_PLAIN_SQLITE = re.compile(r"sqlite(?:\+pysqlite)?:///([^?]*)")


def resolve_url(db: str | os.PathLike | None) -> str:
    """The database URL: ``db`` (a URL or a file path), else $GRASPDB_DB, else ./graspdb.sqlite."""
    value = str(db) if db else os.environ.get(ENV_VAR) or DEFAULT_URL
    if "://" not in value:  # a plain path, quoted: a '%', '?' or '#' in it is part of its name
        # as SQLAlchemy's URL.create("sqlite", database=path).render_as_string() quotes it
        value = "sqlite:///" + quote(str(Path(value).expanduser()), safe=" +/")
    return value


def _sqlite_pragmas(dbapi_conn, _record=None) -> None:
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
    # SQLAlchemy is heavy (0.3-0.4 s): imported only by what needs an engine
    from sqlalchemy import create_engine, event
    from sqlalchemy.exc import DatabaseError

    engine = create_engine(url)
    if engine.dialect.name == "sqlite":
        event.listen(engine, "connect", _sqlite_pragmas)
        if _is_file(engine):
            try:
                with engine.connect() as conn:
                    conn.exec_driver_sql("PRAGMA schema_version").scalar()  # reads the header
            except DatabaseError as exc:
                raise _unreadable(exc, engine.url.database) from None
    return engine


def _unreadable(exc: Exception, name) -> SchemaError:
    """The error for a file whose header cannot be read: locked past the busy timeout,
    or not a SQLite database."""
    why = _first_line(exc)
    if "locked" in why or "busy" in why:  # a writer held it past the timeout
        return DatabaseLockedError(
            f"{name} stayed locked by another writer for "
            f"{tol.SQLITE_BUSY_TIMEOUT:g} s ({why}): try again when it is done"
        )
    if "readonly" in why:  # a WAL file without its -shm, where none can be made
        return ReadOnlyDatabaseError(read_only_wal(name))
    return SchemaError(f"{name} is not a SQLite database ({why})")


def _write_refused(why: str, name) -> SchemaError:
    """The error for a write SQLite refused: the lock another writer held past the
    busy timeout, or a file that is (or turned) read-only."""
    if "readonly" in why:
        return ReadOnlyDatabaseError(f"{name} is read-only ({why}): nothing was written")
    return DatabaseLockedError(
        f"{name} stayed locked by another writer for {tol.SQLITE_BUSY_TIMEOUT:g} s ({why}): "
        "nothing was written; try again when it is done"
    )


def read_only_wal(name) -> str:
    """Why a read-only WAL-mode file cannot be read: SQLite needs its -shm index
    beside it, and neither the file nor its directory can be written to make one."""
    return (
        f"{name} is a WAL database that cannot be read here: its -shm file is missing and "
        "the file or its directory is read-only (copy it somewhere writable, or switch "
        "it to journal_mode=DELETE where it was written)"
    )


def _connect(path: Path) -> sqlite3.Connection:
    """A sqlite3 connection to an existing file (never creates one), pragmas set, in
    autocommit mode (``Database.read`` opens its own read transaction); its header read,
    so that a file that is not a SQLite database raises SchemaError here."""
    try:
        conn = sqlite3.connect(f"file:{quote(str(path))}?mode=rw", uri=True, isolation_level=None)
    except sqlite3.DatabaseError as exc:
        raise SchemaError(f"cannot open {path}: {_first_line(exc)}") from None
    try:
        _sqlite_pragmas(conn)
        conn.execute("PRAGMA schema_version").fetchone()  # reads the header
    except sqlite3.DatabaseError as exc:
        conn.close()
        raise _unreadable(exc, path) from None
    return conn


def _writable(path: Path) -> bool:
    """Whether this process may write ``path`` and make its journal (-wal, -shm or
    -journal) beside it. access(2): the real ids and, for root, its capabilities."""
    return os.access(path, os.W_OK) and os.access(path.parent, os.W_OK | os.X_OK)


def _check_writable(path: Path) -> None:
    """ReadOnlyDatabaseError, before any work, for a database that must be written but
    cannot be: SQLite would open it read-only and fail at the first write."""
    if path.exists() and not os.access(path, os.W_OK):
        raise ReadOnlyDatabaseError(
            f"{path} is read-only (no write permission on the file): "
            "building or migrating writes it; reading it works"
        )
    if not os.access(path.parent, os.W_OK | os.X_OK):
        what = "its journal" if path.exists() else "the new file"
        raise ReadOnlyDatabaseError(
            f"{path}: its directory {path.parent} is read-only ({what} cannot be made there)"
        )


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
    # Alembic is heavy (0.15-0.4 s): imported only to migrate (migrations imports it)
    from alembic.config import Config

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
    from sqlalchemy.exc import DatabaseError  # the engine's errors (SQLAlchemy is loaded)

    try:
        with engine.connect() as conn:
            return revision_of(conn.connection.driver_connection, engine.url.database or engine.url)
    except DatabaseError as exc:
        raise SchemaError(f"cannot read the database: {_first_line(exc)}") from None


def revision_of(conn, name) -> str | None:
    """``current_revision`` on a DB-API (sqlite3) connection; ``name`` words the error."""
    try:
        tables = [
            r[0]
            for r in conn.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table' "
                "AND name NOT LIKE 'sqlite~_%' ESCAPE '~' ORDER BY name"
            )
        ]
        if "alembic_version" not in tables:
            if tables:
                raise SchemaError(
                    f"{name} is not a graspdb database "
                    f"(it has tables {', '.join(sorted(tables)[:5])} but no alembic_version)"
                )
            return None
        rows = conn.execute("SELECT version_num FROM alembic_version").fetchall()
    except sqlite3.DatabaseError as exc:
        raise SchemaError(f"cannot read the database: {_first_line(exc)}") from None
    return rows[0][0] if rows else None


def upgrade(engine: Engine) -> tuple[str | None, str]:
    """Migrate the database to the head revision. Returns (from revision, to revision)."""
    # Alembic is heavy (0.15-0.4 s): imported only to migrate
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
    if rev is None and create:
        upgrade(engine)
        return
    _check_revision(rev, engine.url.database or engine.url)


def _check_revision(rev: str | None, name) -> None:
    """SchemaError unless ``rev`` is the head revision (an empty database: None)."""
    known, head = known_revisions()
    if rev == head:
        return
    if rev is None:
        raise SchemaError(f"{name} is empty: build parts first (graspdb build MESH...)")
    if rev not in known:
        raise _newer(rev, head)
    raise SchemaError(
        f"the database schema ({rev}) is older than this graspdb's ({head}): "
        "run 'graspdb db upgrade' to migrate it"
    )


def driver(session: Session) -> sqlite3.Connection:
    """The session's DB-API (sqlite3) connection, in its transaction, with its pending
    ORM changes flushed: the reads of ``graspdb.store.reads`` run on it."""
    session.flush()
    return session.connection().connection.driver_connection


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
    """An open graspdb database: reads through sqlite3 (``read``), sessions and an engine
    (SQLAlchemy, made when first asked for).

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
            _check_writable(path)
        self._path = path
        self._engine: Engine | None = None
        self._sessions = None
        self._reading = threading.local()  # this thread's open read() connection, if any
        if path is None or create:  # in memory, another URL, or one that may be created
            if check:
                check_schema(self.engine, create=create)
                use_wal(self.engine)
            else:
                self.engine  # noqa: B018 (an unreadable file fails here, as it always did)
            return
        conn = _connect(path)  # an existing file, read as it is: no SQLAlchemy
        try:
            if check:
                _check_revision(revision_of(conn, path), path)
                if _writable(path):  # a read-only file is read as it is (its journal kept)
                    conn.execute("PRAGMA journal_mode=WAL")
        finally:
            conn.close()

    @property
    def engine(self) -> Engine:
        """The SQLAlchemy engine (made on first use)."""
        if self._engine is None:
            self._engine = make_engine(self.url)
        return self._engine

    @contextmanager
    def read(self) -> Iterator[sqlite3.Connection]:
        """A DB-API (sqlite3) connection for ``graspdb.store.reads``, in one read
        transaction (one snapshot of the database for the block).

        A ``read`` inside another one (same thread) is the outer one's connection and
        snapshot: a query's reads in one outer block open one connection, not one each
        (0.6 ms a connection: pragmas, the schema parsed, a cold page cache). Nothing
        stays open after the outermost block."""
        outer = getattr(self._reading, "conn", None)
        if outer is not None:
            yield outer
            return
        if self._path is None:  # in memory or another URL: the engine's own connection
            raw = self.engine.raw_connection()
            try:
                self._reading.conn = raw.driver_connection
                yield raw.driver_connection
            finally:
                self._reading.conn = None
                raw.close()
            return
        conn = _connect(self._path)
        try:
            conn.execute("BEGIN")
            self._reading.conn = conn
            yield conn
        finally:
            self._reading.conn = None
            conn.close()  # ends the read transaction

    @contextmanager
    def session(self) -> Iterator[Session]:
        """A session for reading (no transaction held open longer than the block)."""
        with self._sessionmaker()() as s:
            yield s

    @contextmanager
    def transaction(self) -> Iterator[Session]:
        """One transaction: committed at the end of the block, rolled back on any error.
        A file another writer kept locked past the busy timeout, or one that turned
        read-only, raises DatabaseLockedError or ReadOnlyDatabaseError (rolled back)."""
        from sqlalchemy.exc import OperationalError  # loaded already: sessions need it

        try:
            with self._sessionmaker()() as s, s.begin():
                yield s
        except OperationalError as exc:
            why = _first_line(exc)
            if "locked" in why or "busy" in why or "readonly" in why:
                raise _write_refused(why, self._path or self.url) from None
            raise

    def _sessionmaker(self):
        if self._sessions is None:
            from sqlalchemy.orm import sessionmaker  # heavy: only for sessions

            self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        return self._sessions

    def close(self) -> None:
        if self._engine is not None:
            self._engine.dispose()

    def __enter__(self) -> Database:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _sqlite_path(url: str) -> Path | None:
    """The file of a SQLite URL; None for another database or one in memory."""
    if not url.startswith("sqlite"):
        return None
    plain = _PLAIN_SQLITE.fullmatch(url)
    if plain:
        database = unquote(plain[1])
    else:  # options or a driver: SQLAlchemy's parser (heavy; such URLs are rare)
        from sqlalchemy.engine import make_url

        database = make_url(url).database
    if database in (None, "", ":memory:"):
        return None
    return Path(database)
