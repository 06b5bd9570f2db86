"""Engine setup, schema-revision checks, and what is checked before a database is touched.

Opening a database goes in this order, so that a database twoterm refuses is
never modified: the location is checked (a directory, a missing folder, an
unwritable one), the file is probed without writing (is it SQLite, which
tables, which revision), the decision is made (create, use, refuse), and only
then is an engine with twoterm's pragmas (WAL, busy timeout, foreign keys)
connected. Readers get an engine that cannot write.
"""

from __future__ import annotations

import os
import sqlite3
import sys
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Iterator

from .._resources import migrations_dir
from ..errors import StoreError
from .interrupts import interrupts_held
from .provenance import by_build
from .provenance import stored as stored_provenance

# SQLAlchemy and Alembic are imported where an engine is made, a URL parsed or
# a migration run: they take a few tenths of a second, and `twoterm sql` on a
# SQLite file needs neither (docs/architecture.md, "Light commands").
if TYPE_CHECKING:
    from alembic.config import Config
    from sqlalchemy import Connection, Engine

DEFAULT_DB = "twoterm.db"
#: Tables that make a database twoterm's (with or without an Alembic stamp).
TWOTERM_TABLES = frozenset({"runs", "arms", "episodes"})
#: Seconds a connection waits for another process's write lock.
BUSY_TIMEOUT_S = 60

__all__ = [
    "DEFAULT_DB", "ForeignDatabase", "Probe", "SchemaOutdated", "SchemaUnknown", "StoreError", "connect_readonly",
    "current_revision", "database_url", "display_url", "head_revision", "known_revisions", "open_engine", "probe",
    "sqlite_path", "upgrade", "wrap_db_errors",
]


class SchemaOutdated(StoreError):
    """The database is at an older schema revision than this twoterm."""


class SchemaUnknown(StoreError):
    """The database is at a schema revision this twoterm does not know (a newer twoterm wrote it)."""


class ForeignDatabase(StoreError):
    """The database holds tables but is not a twoterm database; twoterm refuses to write into it."""


def database_url(db: str | os.PathLike | None = None) -> str:
    """Return the SQLAlchemy URL for ``db`` (a path or URL), else $TWOTERM_DB, else ./twoterm.db."""
    if db is not None and not str(db).strip():
        raise StoreError("--db is empty: give a database file path or a SQLAlchemy URL")
    value = str(db) if db is not None else os.environ.get("TWOTERM_DB") or DEFAULT_DB
    if "://" in value:
        from sqlalchemy import exc as sa_exc
        from sqlalchemy.engine import make_url

        try:
            make_url(value)
        except sa_exc.ArgumentError:
            raise StoreError(f"--db {value!r} is not a database URL (expected e.g. sqlite:///path.db or postgresql+psycopg://host/db)") from None
        return value
    return f"sqlite:///{Path(value).expanduser()}"


def display_url(url: str) -> str:
    """Return ``url`` with any password masked, for messages."""
    from sqlalchemy import exc as sa_exc
    from sqlalchemy.engine import make_url

    try:
        return make_url(url).render_as_string(hide_password=True)
    except sa_exc.ArgumentError:
        return url


def sqlite_path(url: str) -> Path | None:
    """Return the file path of a SQLite URL, None for other databases or in-memory SQLite."""
    if _plain_sqlite_url(url):
        db = url.removeprefix("sqlite:///")
        return Path(db) if db and db != ":memory:" else None
    from sqlalchemy.engine import make_url

    u = make_url(url)
    if u.get_backend_name() != "sqlite" or not u.database or u.database == ":memory:":
        return None
    return Path(u.database)


def _plain_sqlite_url(url: str) -> bool:
    # What database_url makes of a file path: SQLAlchemy would parse it to the same
    # path, so it need not be imported. A query string, escape or password goes to SQLAlchemy.
    return url.startswith("sqlite:///") and not any(c in url for c in "?#%@")


def _driver_errors(name: str) -> tuple[type[Exception], ...]:
    """Return sqlite3's error class ``name`` and SQLAlchemy's, if SQLAlchemy is loaded (else it raised none)."""
    sa_exc = sys.modules.get("sqlalchemy.exc")
    return (getattr(sqlite3, name),) + ((getattr(sa_exc, name),) if sa_exc is not None else ())


@contextmanager
def wrap_db_errors(what: str = "database") -> Iterator[None]:
    """Turn the driver's operational errors (locked, disk full, corrupt, not a database) into StoreError.

    Integrity and programming errors are left alone: they mean a bug in
    twoterm, and their traceback is the bug report.
    """
    try:
        yield
    except _driver_errors("OperationalError") as exc:
        raise StoreError(_db_message(what, exc)) from None
    except _driver_errors("DatabaseError") as exc:
        # The base class itself: "file is not a database", "malformed"; subclasses are bugs.
        if type(exc) in _driver_errors("DatabaseError"):
            raise StoreError(_db_message(what, exc)) from None
        raise


def _db_message(what: str, exc: Exception) -> str:
    orig = getattr(exc, "orig", None) or exc
    text = str(orig).splitlines()[0] if str(orig) else type(orig).__name__
    low = text.lower()
    if "disk is full" in low or "no space" in low:
        return f"{what}: the disk is full ({text})"
    if "not a database" in low:
        return f"{what}: not a SQLite database ({text})"
    if "malformed" in low:
        return f"{what}: the database file is truncated or corrupt ({text})"
    if "readonly" in low or "read-only" in low:
        return f"{what}: cannot write ({text})"
    return f"{what}: {text}"


# -- probing without writing ---------------------------------------------------

@dataclass(frozen=True)
class Probe:
    """What a database holds, read without changing it."""

    exists: bool  # False: no file (or no database) yet
    tables: frozenset[str]
    revision: str | None  # the Alembic stamp, if any

    @property
    def empty(self) -> bool:
        return not self.tables

    @property
    def twoterm(self) -> bool:
        """Return whether this looks like a twoterm database (stamped, or holding its tables)."""
        return self.revision in known_revisions() or TWOTERM_TABLES <= self.tables

    @property
    def foreign(self) -> bool:
        """Return whether it holds tables but is not twoterm's."""
        return not self.empty and not self.twoterm


def _writable(path: Path) -> bool:
    # SQLite needs the directory (journal, -wal, -shm beside the file) as well as the file.
    return os.access(path.parent, os.W_OK) and (not path.exists() or os.access(path, os.W_OK))


def connect_readonly(path: Path, *, check_same_thread: bool = True) -> sqlite3.Connection:
    """Return a connection to the SQLite file ``path`` that cannot write to it.

    Where the file and its directory are writable it is opened normally with
    ``query_only``: a ``mode=ro`` connection would create ``-wal`` and ``-shm``
    files beside a WAL database and could not remove them, whereas the last
    normal connection to close removes them. Where they are not writable
    (a read-only directory or filesystem) it is opened ``mode=ro`` if a ``-wal``
    file exists (a writer may be active), else ``immutable=1``, which needs no
    ``-shm``.
    """
    path = Path(path)
    try:
        if _writable(path):
            conn = sqlite3.connect(str(path), check_same_thread=check_same_thread)
            conn.execute("PRAGMA query_only = ON")
        else:
            wal = Path(f"{path}-wal")
            flag = "mode=ro" if wal.exists() else "immutable=1"
            conn = sqlite3.connect(f"{path.resolve().as_uri()}?{flag}", uri=True, check_same_thread=check_same_thread)
        conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_S * 1000}")
    except sqlite3.DatabaseError as exc:
        raise StoreError(_db_message(str(path), exc)) from None
    return conn


def _check_location(path: Path, write: bool) -> None:
    if path.is_dir():
        raise StoreError(f"{path} is a directory, not a database file (give a file path such as {path / DEFAULT_DB})")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise StoreError(f"database directory does not exist: {parent.resolve()}")
    if not parent.is_dir():
        raise StoreError(f"{parent} is not a directory")
    if path.exists() and not path.is_file():
        raise StoreError(f"{path} is not a regular file")
    if not write:
        return
    if not os.access(parent, os.W_OK):
        if path.exists():
            raise StoreError(f"database directory is not writable: {parent.resolve()} (SQLite writes its journal beside the file;"
                             " reading commands still work)")
        raise StoreError(f"database directory is not writable: {parent.resolve()}")
    if path.exists() and not os.access(path, os.W_OK):
        raise StoreError(f"database file is not writable: {path}")


def probe(url: str) -> Probe:
    """Return what the database at ``url`` holds, reading it without changing it."""
    path = sqlite_path(url)
    if path is None:
        from alembic.runtime.migration import MigrationContext
        from sqlalchemy import inspect

        engine = _make_engine(url)
        try:
            with wrap_db_errors(display_url(url)), engine.connect() as conn:

                tables = frozenset(inspect(conn).get_table_names())
                rev = MigrationContext.configure(conn).get_current_revision() if "alembic_version" in tables else None
        finally:
            engine.dispose()
        return Probe(True, tables, rev)
    _check_location(path, write=False)
    if not path.exists() or path.stat().st_size == 0:
        return Probe(path.exists(), frozenset(), None)  # SQLite treats an empty file as an empty database
    with wrap_db_errors(str(path)):
        conn = connect_readonly(path)
        try:
            tables = frozenset(r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type IN ('table', 'view')"))
            rev = None
            if "alembic_version" in tables:
                row = conn.execute("SELECT version_num FROM alembic_version").fetchone()
                rev = row[0] if row else None
        finally:
            conn.close()
    return Probe(True, tables, rev)


# -- migrations -----------------------------------------------------------------

def _alembic_config() -> Config:
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(migrations_dir()))
    return cfg


def head_revision() -> str:
    """Return the schema revision this twoterm writes."""
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(_alembic_config()).get_current_head()


def known_revisions() -> set[str]:
    """Return every schema revision this twoterm knows."""
    from alembic.script import ScriptDirectory

    return {s.revision for s in ScriptDirectory.from_config(_alembic_config()).walk_revisions()}


def current_revision(engine: Engine) -> str | None:
    """Return the database's stamped revision, or None when it has none."""
    from alembic.runtime.migration import MigrationContext

    with wrap_db_errors(), engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


#: The PostgreSQL advisory lock that creating or migrating a twoterm database
#: holds (any 64-bit number no other application on the server uses: "twotermS").
SCHEMA_LOCK = 0x7477_6F74_6572_6D53


@contextmanager
def write_transaction(engine: Engine, what: str = "database", schema: bool = False) -> Iterator[Connection]:
    """Yield a connection in a transaction that holds the write lock from its first statement.

    On SQLite the transaction begins IMMEDIATE: reads inside it see the latest
    committed state and no other writer can commit between them and the
    writes (a deferred transaction would read first and then fail or clash).
    On PostgreSQL rows lock themselves (the unique keys make a second insert
    of the same row wait for the first and then skip it); with ``schema``
    the transaction first takes :data:`SCHEMA_LOCK`, so processes creating or
    migrating one database take turns and each later one finds the work done.
    The lock is a transaction-level one: it goes with the commit or rollback,
    also when the process dies.
    """
    # Ctrl-C held off for the transaction: see store/interrupts.py.
    with interrupts_held(), wrap_db_errors(what), engine.begin() as conn:
        if engine.dialect.name == "sqlite":
            conn.exec_driver_sql("BEGIN IMMEDIATE")
        elif schema and engine.dialect.name == "postgresql":
            conn.exec_driver_sql(f"SELECT pg_advisory_xact_lock({SCHEMA_LOCK})")
        yield conn


def _upgrade_on(conn: Connection, revision: str) -> None:
    from alembic import command

    cfg = _alembic_config()
    cfg.attributes["connection"] = conn
    command.upgrade(cfg, revision)


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Migrate the database to ``revision`` (head by default) in one transaction.

    The whole migration holds the write lock, so two processes upgrading (or
    creating) the same database take turns and the second finds it done.
    """
    with write_transaction(engine, schema=True) as conn:
        _upgrade_on(conn, revision)


def _create_at_head(engine: Engine, url: str) -> None:
    # Another process may be creating the same new file right now: take the
    # lock, then look again, and migrate only what is still empty.
    from alembic.runtime.migration import MigrationContext
    from sqlalchemy import inspect

    with write_transaction(engine, schema=True) as conn:
        tables = set(inspect(conn).get_table_names())
        rev = MigrationContext.configure(conn).get_current_revision() if "alembic_version" in tables else None
        if rev is None and not tables:
            _upgrade_on(conn, "head")
        elif rev is None:
            raise ForeignDatabase(f"{display_url(url)} holds tables but no twoterm schema revision; refusing to write into it")


# -- engines --------------------------------------------------------------------

def _sqlite_pragmas(dbapi_conn, _record) -> None:
    # busy_timeout first: switching a new file to WAL takes a lock that a
    # second process creating the same file must wait for. WAL lets readers
    # run beside the single writer; foreign keys are off by default in SQLite.
    cur = dbapi_conn.cursor()
    cur.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_S * 1000}")
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.close()


_DRIVER_HINT = {"postgresql": "pip install 'twoterm[postgres]' (psycopg 3) and use postgresql+psycopg://", "mysql": "pip install pymysql and use mysql+pymysql://"}


def _make_engine(url: str, **kw) -> Engine:
    from sqlalchemy import create_engine
    from sqlalchemy import exc as sa_exc
    from sqlalchemy.engine import make_url

    try:
        return create_engine(url, **kw)
    except sa_exc.NoSuchModuleError:
        name = make_url(url).drivername
        raise StoreError(f"--db {display_url(url)}: unknown database dialect {name!r} (use a path, sqlite:///, postgresql+psycopg://, ...)") from None
    except ImportError as exc:
        backend = make_url(url).get_backend_name()
        hint = _DRIVER_HINT.get(backend, "install its driver")
        raise StoreError(f"--db {display_url(url)}: the database driver is not installed ({exc.name or exc}); {hint}") from None
    except (sa_exc.ArgumentError, TypeError, ValueError) as exc:
        raise StoreError(f"--db {display_url(url)}: {exc}") from None


def _writer_engine(url: str) -> Engine:
    from sqlalchemy import event

    engine = _make_engine(url)
    if engine.dialect.name == "sqlite":
        event.listen(engine, "connect", _sqlite_pragmas)
    return engine


def _reader_engine(url: str) -> Engine:
    path = sqlite_path(url)
    if path is None:
        return _make_engine(url)
    # No WAL switch, no pragma that writes: the file is left as found.
    from sqlalchemy.pool import NullPool

    return _make_engine("sqlite://", creator=lambda: connect_readonly(path, check_same_thread=False), poolclass=NullPool)


def _check_revision(found: Probe, db, url: str) -> None:
    rev, head = found.revision, head_revision()
    if rev is None or rev == head:
        return
    if rev in known_revisions():
        where = f" --db {db}" if db is not None else ""
        raise SchemaOutdated(
            f"database {display_url(url)} is at schema revision {rev}, this twoterm uses {head}: run `twoterm db upgrade{where}`"
        )
    raise SchemaUnknown(f"database {display_url(url)} is at schema revision {rev}, unknown to this twoterm (head {head}); a newer twoterm wrote it")


def open_engine(db: str | os.PathLike | None = None, create: bool = True, check: bool = True, readonly: bool = False,
                force: bool = False) -> Engine:
    """Return an engine on ``db``, at the head revision when ``check``.

    A new (empty) database is created at head when ``create`` (and ``check``);
    an older one raises :class:`SchemaOutdated` naming ``twoterm db upgrade``;
    an unknown revision raises :class:`SchemaUnknown`; a database with other
    tables raises :class:`ForeignDatabase` unless ``force``. All of this is
    decided before anything is written. ``check=False`` skips the revision
    check (for ``twoterm db upgrade`` and ``db info``). ``readonly`` returns an
    engine that cannot write and sets no pragma that writes; it also works on
    a read-only directory or filesystem.
    """
    url = database_url(db)
    path = sqlite_path(url)
    if path is not None:
        _check_location(path, write=not readonly)
    found = probe(url)
    if path is not None and not found.exists and (readonly or not create):
        raise StoreError(f"no database at {path}")
    if found.empty and (readonly or not create) and check:
        raise StoreError(f"{display_url(url)} is empty")
    if found.foreign and not force and (check or not readonly):
        raise ForeignDatabase(f"{display_url(url)} holds tables ({', '.join(sorted(found.tables)[:5])}) but is not a twoterm database;"
                              " refusing to use it (twoterm db upgrade --force would add twoterm's tables beside them)")
    if found.twoterm and found.revision is None and not force and (check or not readonly):
        raise ForeignDatabase(f"{display_url(url)} holds twoterm's tables but no twoterm schema revision; refusing to write into it")
    if check:
        _check_revision(found, db, url)
    if readonly:
        return _reader_engine(url)
    engine = _writer_engine(url)
    if check and create and found.empty:
        _create_at_head(engine, url)
        _check_revision(Probe(True, frozenset(), current_revision(engine)), db, url)
    return engine


def row_counts(engine: Engine, tables: tuple[str, ...]) -> dict[str, int | None]:
    """Return the number of rows of each of ``tables`` (None for a table the database lacks)."""
    from sqlalchemy import inspect

    with wrap_db_errors(), engine.connect() as conn:
        names = set(inspect(conn).get_table_names())
        # The names are twoterm's own table names, never user input.
        return {t: conn.exec_driver_sql(f'SELECT COUNT(*) FROM "{t}"').scalar() if t in names else None for t in tables}


#: The tables ``describe`` counts, in the order it lists them.
TABLES = ("runs", "arms", "episodes", "steps", "step_clearances", "predicate_activations")


@dataclass(frozen=True)
class Description:
    """What ``twoterm db info`` says of a database: where, which revision, in what state, how many rows."""

    url: str  # masked
    revision: str | None
    head: str
    state: str  # current | needs `twoterm db upgrade` | unknown | empty | no schema revision | not a twoterm database
    rows: dict[str, int | None]  # per table; None where the table is absent
    steps_inherited: int | None  # leading steps taken from shared trunks instead of simulated (None before 0004)
    #: What produced the runs, grouped by what can change a number: (provenance, run ids); empty without runs.
    provenance: tuple = ()


def describe(db: str | os.PathLike | None = None) -> Description:
    """Return the database's description, opening it read-only."""
    from sqlalchemy import inspect

    url = database_url(db)
    engine = open_engine(db, create=False, check=False, readonly=True)
    try:
        found = probe(url)
        head = head_revision()
        if found.foreign:
            state = "not a twoterm database"
        elif found.revision == head:
            state = "current"
        elif found.revision in known_revisions():
            state = "needs `twoterm db upgrade`"
        elif found.revision is None:
            state = "empty" if found.empty else "no schema revision"
        else:
            state = "unknown"
        rows = row_counts(engine, TABLES)
        inherited = None
        if rows.get("episodes") is not None:
            with wrap_db_errors(), engine.connect() as conn:
                cols = {c["name"] for c in inspect(conn).get_columns("episodes")}
                if "inherited_steps" in cols:
                    inherited = int(conn.exec_driver_sql("SELECT COALESCE(SUM(inherited_steps), 0) FROM episodes").scalar())
        groups = ()
        if rows.get("runs"):
            with wrap_db_errors(), engine.connect() as conn:
                groups = tuple(by_build(stored_provenance(conn)))
        return Description(display_url(url), found.revision, head, state, rows, inherited, groups)
    finally:
        engine.dispose()
