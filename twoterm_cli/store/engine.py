"""Engine setup and schema-revision checks."""

from __future__ import annotations

import os
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, create_engine, event, inspect
from sqlalchemy.engine import make_url

from .._resources import migrations_dir

DEFAULT_DB = "twoterm.db"


class StoreError(Exception):
    """The results database cannot be opened or used as asked."""


class SchemaOutdated(StoreError):
    """The database is at an older schema revision than this twoterm."""


class SchemaUnknown(StoreError):
    """The database is at a schema revision this twoterm does not know (a newer twoterm wrote it)."""


def database_url(db: str | os.PathLike | None = None) -> str:
    """Return the SQLAlchemy URL for ``db`` (a path or URL), else $TWOTERM_DB, else ./twoterm.db."""
    value = str(db) if db is not None else os.environ.get("TWOTERM_DB") or DEFAULT_DB
    if "://" in value:
        make_url(value)  # raises on a malformed URL
        return value
    return f"sqlite:///{Path(value).expanduser()}"


def sqlite_path(url: str) -> Path | None:
    """Return the file path of a SQLite URL, None for other databases or in-memory SQLite."""
    u = make_url(url)
    if u.get_backend_name() != "sqlite" or not u.database or u.database == ":memory:":
        return None
    return Path(u.database)


def _sqlite_pragmas(dbapi_conn, _record) -> None:
    # WAL lets readers run beside the single writer (and two writers take turns
    # within the busy timeout); foreign keys are off by default in SQLite.
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA busy_timeout=60000")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.close()


def _alembic_config() -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(migrations_dir()))
    return cfg


def head_revision() -> str:
    """Return the schema revision this twoterm writes."""
    return ScriptDirectory.from_config(_alembic_config()).get_current_head()


def known_revisions() -> set[str]:
    """Return every schema revision this twoterm knows."""
    return {s.revision for s in ScriptDirectory.from_config(_alembic_config()).walk_revisions()}


def current_revision(engine: Engine) -> str | None:
    """Return the database's stamped revision, or None when it has none."""
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Migrate the database to ``revision`` (head by default)."""
    cfg = _alembic_config()
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, revision)


def _check_writable(url: str) -> None:
    path = sqlite_path(url)
    if path is None:
        return
    parent = path.resolve().parent
    if not parent.is_dir():
        raise StoreError(f"database directory does not exist: {parent}")
    if not path.exists() and not os.access(parent, os.W_OK):
        raise StoreError(f"database directory is not writable: {parent}")
    if path.exists() and not os.access(path, os.W_OK):
        raise StoreError(f"database file is not writable: {path}")


def open_engine(db: str | os.PathLike | None = None, create: bool = True, check: bool = True) -> Engine:
    """Return an engine on ``db`` at the head revision.

    A new (empty) database is created at head when ``create``; an older one
    raises :class:`SchemaOutdated` naming ``twoterm db upgrade``; an unknown
    revision raises :class:`SchemaUnknown`. ``check=False`` skips the revision
    check (for ``twoterm db upgrade`` itself).
    """
    url = database_url(db)
    _check_writable(url)
    path = sqlite_path(url)
    if path is not None and not path.exists() and not create:
        raise StoreError(f"no database at {path}")
    engine = create_engine(url, future=True)
    if engine.dialect.name == "sqlite":
        event.listen(engine, "connect", _sqlite_pragmas)
    if not check:
        return engine
    rev = current_revision(engine)
    head = head_revision()
    if rev is None:
        if inspect(engine).get_table_names():
            raise StoreError(f"{url} holds tables but no twoterm schema revision; refusing to write into it")
        if not create:
            raise StoreError(f"{url} is empty")
        upgrade(engine)
        return engine
    if rev == head:
        return engine
    if rev in known_revisions():
        where = f" --db {db}" if db is not None else ""
        raise SchemaOutdated(
            f"database {url} is at schema revision {rev}, this twoterm uses {head}: run `twoterm db upgrade{where}`"
        )
    raise SchemaUnknown(f"database {url} is at schema revision {rev}, unknown to this twoterm (head {head}); a newer twoterm wrote it")
