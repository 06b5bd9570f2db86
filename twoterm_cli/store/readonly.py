"""Read-only SQL over a results database, refusing any statement that would write."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from sqlalchemy import create_engine, text

from .engine import StoreError, database_url, sqlite_path


class ReadOnlyViolation(StoreError):
    """A statement given to the read-only query would write or attach."""


# PRAGMAs that only read (and only when given no value).
_READ_PRAGMAS = {
    "table_info", "table_xinfo", "table_list", "index_list", "index_info", "index_xinfo",
    "foreign_key_list", "foreign_key_check", "user_version", "schema_version", "application_id",
    "page_count", "page_size", "journal_mode", "compile_options", "database_list", "function_list",
    "collation_list", "pragma_list", "module_list", "encoding", "integrity_check", "quick_check",
    "freelist_count", "data_version", "foreign_keys", "busy_timeout", "query_only",
}

_ALLOWED = {sqlite3.SQLITE_SELECT, sqlite3.SQLITE_READ, sqlite3.SQLITE_FUNCTION, getattr(sqlite3, "SQLITE_RECURSIVE", 33)}

_ACTION_NAMES = {
    v: k.removeprefix("SQLITE_") for k, v in vars(sqlite3).items()
    if k.startswith("SQLITE_") and isinstance(v, int) and k not in ("SQLITE_OK", "SQLITE_DENY", "SQLITE_IGNORE")
    and k.isupper() and not k.startswith("SQLITE_LIMIT")
}


def _authorizer(refused: list[str]):
    def check(action: int, arg1, arg2, _db, _trigger) -> int:
        if action in _ALLOWED:
            return sqlite3.SQLITE_OK
        if action == sqlite3.SQLITE_PRAGMA and arg2 is None and (arg1 or "").lower() in _READ_PRAGMAS:
            return sqlite3.SQLITE_OK
        name = _ACTION_NAMES.get(action, str(action))
        refused.append(f"{name} {arg1}" + (f"={arg2}" if action == sqlite3.SQLITE_PRAGMA and arg2 is not None else "") if arg1 else name)
        return sqlite3.SQLITE_DENY

    return check


def query(db: str | None, sql: str) -> tuple[list[str], list[tuple]]:
    """Return (column names, rows) of one read-only statement on ``db``.

    SQLite files are opened with ``mode=ro`` and an authorizer that denies
    every action but reading; a writing statement raises ReadOnlyViolation
    and changes nothing. Other databases run it in a transaction that is
    always rolled back.
    """
    url = database_url(db)
    path = sqlite_path(url)
    if path is None:
        engine = create_engine(url)
        with engine.connect() as conn:
            trans = conn.begin()
            try:
                res = conn.execute(text(sql))
                cols = list(res.keys()) if res.returns_rows else []
                rows = [tuple(r) for r in res] if res.returns_rows else []
            finally:
                trans.rollback()
        return cols, rows
    if not Path(path).exists():
        raise StoreError(f"no database at {path}")
    conn = sqlite3.connect(f"{Path(path).resolve().as_uri()}?mode=ro", uri=True)
    refused: list[str] = []
    try:
        conn.set_authorizer(_authorizer(refused))
        try:
            cur = conn.execute(sql)
            rows = cur.fetchall()
        except sqlite3.DatabaseError as exc:
            if refused:
                # DROP/CREATE first touch sqlite_master; name the statement's own action.
                main = next((r for r in refused if "sqlite_master" not in r and "sqlite_temp_master" not in r), refused[0])
                raise ReadOnlyViolation(f"refused: twoterm sql is read-only ({main} is not allowed)") from None
            if "readonly" in str(exc) or "read-only" in str(exc):
                raise ReadOnlyViolation(f"refused: twoterm sql is read-only ({exc})") from None
            raise StoreError(f"SQL error: {exc}") from None
        except sqlite3.ProgrammingError as exc:
            raise StoreError(f"SQL error: {exc}") from None
        cols = [d[0] for d in cur.description] if cur.description else []
        return cols, rows
    finally:
        conn.close()
