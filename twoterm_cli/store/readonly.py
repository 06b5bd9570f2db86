"""Read-only SQL over a results database: streamed, time-limited, refusing any statement that would write."""

from __future__ import annotations

import re
import sqlite3
import threading
import time
from contextlib import contextmanager
from typing import Callable, Iterator

from ..errors import StoreError, TwotermError

# The engine module (SQLAlchemy) is imported when a query runs: `twoterm sql`'s
# options import this module, and --help loads no database library
# (docs/architecture.md, "Light commands").

#: Seconds a query may run by default (`twoterm sql --timeout`).
DEFAULT_TIMEOUT_S = 300.0
#: Longest string or blob a query may build (SQLite's own limit is 1 GB).
MAX_VALUE_BYTES = 1 << 27
# The progress handler runs every this many SQLite VM instructions: often
# enough that a timeout or Ctrl-C stops a query within milliseconds.
_PROGRESS_OPS = 1000
_FETCH = 256


class ReadOnlyViolation(StoreError):
    """A statement given to the read-only query would write, attach or call an unsafe function."""


class QueryTimeout(StoreError):
    """A read-only query ran longer than its time limit and was stopped."""


class QueryCancelled(TwotermError):
    """A read-only query was stopped by its caller (Ctrl-C)."""


# PRAGMAs that only read when given no value.
_READ_PRAGMAS = {
    "table_info", "table_xinfo", "table_list", "index_list", "index_info", "index_xinfo",
    "foreign_key_list", "foreign_key_check", "user_version", "schema_version", "application_id",
    "page_count", "page_size", "journal_mode", "compile_options", "database_list", "function_list",
    "collation_list", "pragma_list", "module_list", "encoding", "integrity_check", "quick_check",
    "freelist_count", "data_version", "foreign_keys", "busy_timeout", "query_only",
}
# PRAGMAs whose argument names a table or index (or a row limit) instead of setting a value.
_READ_PRAGMAS_WITH_ARGUMENT = {
    "table_info", "table_xinfo", "table_list", "index_list", "index_info", "index_xinfo",
    "foreign_key_list", "foreign_key_check", "integrity_check", "quick_check",
}
# Functions that reach outside the database or hand out C pointers: fts3_tokenizer
# returns (and accepts) a tokenizer's address, load_extension runs native code, the
# shell's file functions read and write arbitrary files.
UNSAFE_FUNCTIONS = frozenset({
    "load_extension", "fts3_tokenizer", "fts5", "readfile", "writefile", "edit", "fsdir", "zipfile",
    "sqlar_compress", "sqlar_uncompress", "shell_add_schema",
})

_ALLOWED = {sqlite3.SQLITE_SELECT, sqlite3.SQLITE_READ, getattr(sqlite3, "SQLITE_RECURSIVE", 33)}

_ACTION_NAMES = {
    v: k.removeprefix("SQLITE_") for k, v in vars(sqlite3).items()
    if k.startswith("SQLITE_") and isinstance(v, int) and k not in ("SQLITE_OK", "SQLITE_DENY", "SQLITE_IGNORE")
    and k.isupper() and not k.startswith("SQLITE_LIMIT")
}


def _authorizer(refused: list[str]):
    def check(action: int, arg1, arg2, _db, _trigger) -> int:
        if action in _ALLOWED:
            return sqlite3.SQLITE_OK
        if action == sqlite3.SQLITE_FUNCTION:
            if (arg2 or "").lower() not in UNSAFE_FUNCTIONS:
                return sqlite3.SQLITE_OK
            refused.append(f"function {arg2}()")
            return sqlite3.SQLITE_DENY
        if action == sqlite3.SQLITE_PRAGMA:
            name = (arg1 or "").lower()
            if (arg2 is None and name in _READ_PRAGMAS) or (arg2 is not None and name in _READ_PRAGMAS_WITH_ARGUMENT):
                return sqlite3.SQLITE_OK
        name = _ACTION_NAMES.get(action, str(action))
        refused.append(f"{name} {arg1}" + (f"={arg2}" if action == sqlite3.SQLITE_PRAGMA and arg2 is not None else "") if arg1 else name)
        return sqlite3.SQLITE_DENY

    return check


def unique_columns(names: list[str]) -> list[str]:
    """Return ``names`` with repeats made distinct: ``a, a, b`` becomes ``a, a_2, b``."""
    seen = set(names)
    out, count = [], {}
    for n in names:
        if n not in count:
            count[n] = 1
            out.append(n)
            continue
        k = count[n]
        while True:
            k += 1
            cand = f"{n}_{k}"
            if cand not in seen:
                break
        count[n] = k
        seen.add(cand)
        out.append(cand)
    return out


class Rows:
    """The result of a streamed query: ``columns`` (as the statement named them) and rows as fetched."""

    def __init__(self, columns: list[str], fetch: Callable[[], list[tuple]], translate):
        self.columns = columns
        self._fetch = fetch
        self._translate = translate

    def __iter__(self) -> Iterator[tuple]:
        while True:
            with self._translate():
                batch = self._fetch()
            if not batch:
                return
            yield from batch


@contextmanager
def stream(db: str | None, sql: str, timeout_s: float | None = DEFAULT_TIMEOUT_S,
           cancelled: Callable[[], bool] | None = None) -> Iterator[Rows]:
    """Yield the rows of one read-only statement on ``db`` as SQLite produces them.

    SQLite files are opened so they cannot be written (see
    :func:`~twoterm_cli.store.engine.connect_readonly`) and with an
    authorizer that denies every action but reading, attaching and unsafe
    functions included: a writing statement raises ReadOnlyViolation and
    changes nothing. The query stops with QueryTimeout after ``timeout_s``
    seconds (None or 0: no limit) and with QueryCancelled as soon as
    ``cancelled()`` returns true; both are checked while SQLite works, not
    only between rows. PostgreSQL runs the statement as a server-side
    cursor in a ``READ ONLY`` transaction with a ``statement_timeout``, always
    rolled back (see :func:`_stream_postgres`). Other databases run it in a
    transaction that is always rolled back (no time limit there).
    """
    from .engine import connect_readonly, database_url, probe, sqlite_path

    url = database_url(db)
    path = sqlite_path(url)
    if path is None and url.startswith("postgresql"):
        with _stream_postgres(url, sql, timeout_s, cancelled) as rows:
            yield rows
        return
    if path is None:
        with _stream_other(url, sql) as rows:
            yield rows
        return
    # The probe names a directory, a garbage or truncated file clearly (SQLite
    # would answer "SELECT 1" from a text file without complaint).
    if not probe(url).exists:
        raise StoreError(f"no database at {path}")
    conn = connect_readonly(path)
    refused: list[str] = []
    deadline = time.monotonic() + timeout_s if timeout_s else None

    def progress() -> int:
        if cancelled is not None and cancelled():
            return 1
        return 1 if deadline is not None and time.monotonic() > deadline else 0

    @contextmanager
    def translate():
        try:
            yield
        except sqlite3.DatabaseError as exc:
            if cancelled is not None and cancelled():
                raise QueryCancelled("query stopped") from None
            if "interrupted" in str(exc) and deadline is not None and time.monotonic() > deadline:
                raise QueryTimeout(f"query stopped after {timeout_s:g} s (raise the limit with --timeout SECONDS, 0 for none)") from None
            if refused:
                # DROP/CREATE first touch sqlite_master; name the statement's own action.
                main = next((r for r in refused if "sqlite_master" not in r and "sqlite_temp_master" not in r), refused[0])
                raise ReadOnlyViolation(f"refused: twoterm sql is read-only ({main} is not allowed)") from None
            if "readonly" in str(exc) or "read-only" in str(exc):
                raise ReadOnlyViolation(f"refused: twoterm sql is read-only ({exc})") from None
            raise StoreError(f"SQL error: {exc}") from None
        except (sqlite3.ProgrammingError, sqlite3.Warning) as exc:
            # e.g. "You can only execute one statement at a time."
            raise StoreError(f"SQL error: {exc}") from None

    try:
        if hasattr(conn, "setlimit"):
            conn.setlimit(sqlite3.SQLITE_LIMIT_LENGTH, MAX_VALUE_BYTES)
        conn.set_authorizer(_authorizer(refused))
        conn.set_progress_handler(progress, _PROGRESS_OPS)
        with translate():
            cur = conn.execute(sql)
        cols = [d[0] for d in cur.description] if cur.description else []
        yield Rows(cols, lambda: cur.fetchmany(_FETCH), translate)
    finally:
        conn.close()


@contextmanager
def _user_sql_errors() -> Iterator[None]:
    # Here a syntax error or a missing table is the user's statement, not a bug.
    from sqlalchemy import exc as sa_exc

    try:
        yield
    except sa_exc.DBAPIError as exc:
        raise StoreError(f"SQL error: {str(exc.orig).splitlines()[0] if exc.orig else exc}") from None


@contextmanager
def _stream_other(url: str, sql: str) -> Iterator[Rows]:
    from sqlalchemy import text

    from .engine import _make_engine, display_url, wrap_db_errors

    engine = _make_engine(url)
    try:
        with wrap_db_errors(display_url(url)), engine.connect() as conn:
            trans = conn.begin()
            try:
                with _user_sql_errors():
                    res = conn.execution_options(stream_results=True).execute(text(sql))
                cols = list(res.keys()) if res.returns_rows else []
                fetch = (lambda: [tuple(r) for r in res.fetchmany(_FETCH)]) if res.returns_rows else (lambda: [])
                yield Rows(cols, fetch, _user_sql_errors)
            finally:
                trans.rollback()
    finally:
        engine.dispose()


def query(db: str | None, sql: str, timeout_s: float | None = DEFAULT_TIMEOUT_S) -> tuple[list[str], list[tuple]]:
    """Return (column names, all rows) of one read-only statement on ``db`` (see :func:`stream`)."""
    with stream(db, sql, timeout_s) as rows:
        return rows.columns, list(rows)


# -- PostgreSQL ---------------------------------------------------------------------

#: Words a read-only statement may start with on PostgreSQL (after comments and parentheses).
_PG_READ_STARTS = frozenset({"SELECT", "WITH", "VALUES", "TABLE"})
#: Functions refused on PostgreSQL although a read-only transaction allows them:
#: they change settings (set_config could lift the time limit), signal other
#: sessions, take locks that outlive the query, or reach the server's files.
PG_UNSAFE_FUNCTIONS = frozenset({
    "set_config", "pg_terminate_backend", "pg_cancel_backend", "pg_reload_conf", "pg_rotate_logfile", "pg_log_backend_memory_contexts",
    "pg_read_file", "pg_read_binary_file", "pg_ls_dir", "pg_stat_file", "pg_notify",
    "lo_import", "lo_export", "lo_create", "lo_creat", "lo_unlink", "lo_put", "lo_from_bytea", "lo_open", "lo_truncate",
    "pg_advisory_lock", "pg_advisory_lock_shared", "pg_try_advisory_lock", "pg_try_advisory_lock_shared",
    "dblink", "dblink_exec", "dblink_connect", "dblink_send_query",
})
_PG_CALL = re.compile(r"\b([A-Za-z_][A-Za-z0-9_]*)\s*\(")
_PG_COMMENTS = re.compile(r"--[^\n]*|/\*.*?\*/", re.S)
_PG_STRINGS = re.compile(r"'(?:[^']|'')*'")
_PG_WRITE_WORD = re.compile(r"\b(INSERT|UPDATE|DELETE|MERGE|CREATE|DROP|ALTER|TRUNCATE|GRANT|REVOKE|COPY|CALL|DO|VACUUM|REINDEX|CLUSTER|LOCK|COMMIT|ROLLBACK|BEGIN)\b", re.I)


def _pg_refusal(sql: str) -> str | None:
    """Return what makes ``sql`` not a read-only statement twoterm runs on PostgreSQL, or None."""
    bare = _PG_COMMENTS.sub(" ", sql).lstrip(" \t\r\n(")
    word = (re.match(r"[A-Za-z]+", bare) or [""])[0].upper()
    if word not in _PG_READ_STARTS:
        return f"{word or 'this statement'} is not allowed"
    for name in _PG_CALL.findall(bare):
        if name.lower() in PG_UNSAFE_FUNCTIONS:
            return f"function {name.lower()}() is not allowed"
    return None


@contextmanager
def _stream_postgres(url: str, sql: str, timeout_s: float | None, cancelled: Callable[[], bool] | None) -> Iterator[Rows]:
    """Yield the rows of one read-only statement on a PostgreSQL database.

    Four guards, each enough for the common case and together for the odd one:
    the statement must start as a query (SELECT, WITH, VALUES, TABLE); it runs
    as a server-side cursor (``DECLARE ... CURSOR FOR``), which PostgreSQL
    accepts only for one query without data-modifying parts, sent with the
    extended protocol, which carries exactly one statement (no ``; COMMIT;
    DELETE``); the transaction is ``SET TRANSACTION READ ONLY`` (no table,
    sequence or large-object write) and is always rolled back; a few
    functions a read-only transaction still allows are refused by name
    (:data:`PG_UNSAFE_FUNCTIONS`). A ``statement_timeout`` stops a long query
    (and each fetch) on the server; ``cancelled()`` is polled by a thread that
    cancels the query on the server. A database role with only SELECT
    rights is still the strongest guard: see docs/distributed.md.
    """
    why = _pg_refusal(sql)
    if why is not None:
        raise ReadOnlyViolation(f"refused: twoterm sql is read-only ({why})")
    import psycopg
    from psycopg import errors as pg_errors

    from .engine import _make_engine, display_url, wrap_db_errors

    engine = _make_engine(url)
    stop = threading.Event()
    state = {"cancelled": False}

    def translate_error(exc: Exception) -> Exception:
        if isinstance(exc, pg_errors.QueryCanceled):
            if state["cancelled"]:
                return QueryCancelled("query stopped")
            return QueryTimeout(f"query stopped after {timeout_s:g} s (raise the limit with --timeout SECONDS, 0 for none)")
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if isinstance(exc, pg_errors.ReadOnlySqlTransaction) or "data-modifying" in first:
            return ReadOnlyViolation(f"refused: twoterm sql is read-only ({first})")
        if "multiple commands" in first:
            return ReadOnlyViolation("refused: twoterm sql is read-only and runs one statement at a time")
        if isinstance(exc, pg_errors.SyntaxError):
            # A query cursor cannot hold a write: name the write rather than the parser's complaint.
            word = _PG_WRITE_WORD.search(_PG_COMMENTS.sub(" ", _PG_STRINGS.sub("''", sql)))
            if word:
                return ReadOnlyViolation(f"refused: twoterm sql is read-only ({word.group(1).upper()} is not allowed)")
        return StoreError(f"SQL error: {first}")

    @contextmanager
    def translate():
        try:
            yield
        except psycopg.Error as exc:
            raise translate_error(exc) from None

    def watch(conn) -> None:
        while not stop.wait(0.05):
            if cancelled():
                state["cancelled"] = True
                conn.cancel()
                return

    try:
        with wrap_db_errors(display_url(url)):
            raw = engine.raw_connection()
    except StoreError:
        engine.dispose()
        raise
    except psycopg.Error as exc:
        # raw_connection hands the driver's own error through (an unreachable server, a refused login).
        engine.dispose()
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise StoreError(f"{display_url(url)}: {first}") from None
    conn = raw.driver_connection
    watcher = None
    try:
        with translate():
            conn.execute("SET TRANSACTION READ ONLY")
            # 0 means no limit to PostgreSQL as to --timeout.
            conn.execute(f"SET LOCAL statement_timeout = {int(round((timeout_s or 0) * 1000))}")
        if cancelled is not None:
            watcher = threading.Thread(target=watch, args=(conn,), name="twoterm-sql-cancel", daemon=True)
            watcher.start()
        cur = conn.cursor(name="twoterm_sql")
        with translate():
            cur.execute(sql)
        cols = [d.name for d in cur.description] if cur.description else []
        yield Rows(cols, lambda: cur.fetchmany(_FETCH), translate)
    finally:
        stop.set()
        if watcher is not None:
            watcher.join()
        try:
            conn.rollback()
        except psycopg.Error:
            pass
        raw.close()
        engine.dispose()
