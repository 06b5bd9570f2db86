"""The store: runs, arms and the single-writer episode recording that resume relies on."""

from __future__ import annotations

import json
import os
import socket
from contextlib import contextmanager
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Iterator

from sqlalchemy import Connection, Engine, delete, insert, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from ..arms import ArmConfig
from ..errors import StoreError
from .engine import database_url, display_url, open_engine, wrap_db_errors, write_transaction
from .interrupts import interrupts_held
from .models import Arm, Episode, PredicateActivation, Run, Step, StepClearance
from .provenance import Provenance
from .provenance import collect as collect_provenance
from .provenance import stored as stored_provenance
from .provenance import to_columns as provenance_columns
from ..rollout.records import EpisodeRecord


class WorkcellNameClash(StoreError):
    """A workcell name already names different workcell content in this database."""


def _now() -> datetime:
    return datetime.now(timezone.utc).replace(tzinfo=None)


class Store:
    """A results database. One process writes episodes; any number may read."""

    def __init__(self, engine: Engine, url: str):
        self.engine = engine
        self.url = url

    @property
    def display_url(self) -> str:
        """Return the URL with any password masked."""
        return display_url(self.url)

    @contextmanager
    def session(self) -> Iterator[Session]:
        """Yield a session that commits on success, rolls back on error, and always closes.

        A locked, full, read-only or corrupt database raises StoreError.
        """
        with interrupts_held():  # see store/interrupts.py: Ctrl-C must not cut a transaction in half
            s = Session(self.engine, expire_on_commit=False)
            try:
                with wrap_db_errors(self.display_url):
                    yield s
                    s.commit()
            except BaseException:
                s.rollback()
                raise
            finally:
                s.close()

    # -- runs -----------------------------------------------------------------
    def start_run(self, command: str, argv: list[str], provenance: Provenance | None = None) -> int:
        """Return the id of a new run row with status 'running', recording what produced it.

        ``provenance`` defaults to this process's (:func:`~twoterm_cli.store.provenance.collect`, local executor).
        """
        prov = provenance if provenance is not None else collect_provenance()
        with self.session() as s:
            run = Run(
                command=command, argv=json.dumps(list(argv)), started_at=_now(), finished_at=None,
                status="running", host=socket.gethostname(), pid=os.getpid(), **provenance_columns(prov),
            )
            s.add(run)
            s.flush()
            return run.id

    def run_provenance(self) -> dict[int, Provenance]:
        """Return every run's provenance by run id ("unknown" fields for runs stored before schema 0005)."""
        with wrap_db_errors(self.display_url), self.engine.connect() as conn:
            return stored_provenance(conn)

    def finish_run(self, run_id: int, status: str = "finished") -> None:
        """Mark a run finished (or interrupted, failed) now."""
        with self.session() as s:
            s.execute(update(Run).where(Run.id == run_id).values(status=status, finished_at=_now()))

    def mark_stale_runs(self) -> list[int]:
        """Mark 'interrupted' the runs of this host still 'running' whose process is gone; return their ids.

        A run records its host and pid; only runs of this host can be checked
        (a pid means nothing on another machine), and a run without a pid
        (written before schema 0004) is left alone. Their finished_at stays
        NULL: when the process died is not known.
        """
        host = socket.gethostname()
        with self.session() as s:
            rows = s.execute(select(Run.id, Run.pid, Run.started_at).where(Run.status == "running", Run.host == host)).all()
            stale = [r.id for r in rows if r.pid is not None and not _process_alive(r.pid, r.started_at)]
            if stale:
                s.execute(update(Run).where(Run.id.in_(stale), Run.status == "running").values(status="interrupted"))
        return stale

    # -- arms -----------------------------------------------------------------
    def check_workcell_names(self, arms: list[ArmConfig]) -> None:
        """Raise WorkcellNameClash if a workcell name of ``arms`` already names other content in this database.

        Tables, figures and ``report --workcell NAME`` know a workcell by its
        name, so one name must mean one workcell per database (identity stays
        the content digest; rows from before digests were stored are not compared).
        """
        mine: dict[str, str] = {}
        for a in arms:
            if a.workcell_digest:
                mine.setdefault(a.workcell, a.workcell_digest)
        if not mine:
            return
        with self.session() as s:
            rows = s.execute(select(Arm.workcell, Arm.workcell_digest).distinct()
                             .where(Arm.workcell.in_(list(mine)), Arm.workcell_digest.is_not(None), Arm.workcell_digest != ""))
            for name, dig in rows:
                if dig != mine[name]:
                    raise WorkcellNameClash(
                        f"{self.display_url} already holds a different workcell named {name!r} (content {dig}, this one "
                        f"{mine[name]}); give the edited file a new name, or use another --db")

    def arm_id(self, arm: ArmConfig) -> int:
        """Return the id of ``arm``, inserting it if new (arms are keyed by config hash)."""
        h = arm.config_hash
        with self.session() as s:
            found = s.scalar(select(Arm.id).where(Arm.config_hash == h))
            if found is not None:
                return found
        values = dict(
            config_hash=h, workcell=arm.workcell, policy=arm.policy, predicate=arm.predicate,
            margin_m=arm.margin_m, floor_m=arm.floor_m, fallback=arm.fallback, horizon=arm.horizon,
            noise_kind=arm.noise_kind, noise_sigma_m=arm.noise_sigma_m, config_json=arm.to_json(),
            workcell_digest=arm.workcell_digest, max_steps=arm.max_steps, backend=arm.backend,
            policy_digest=arm.policy_digest,
        )
        with write_transaction(self.engine, self.display_url) as conn:
            # Another command may insert the same arm at the same moment: whoever is second reads the first's row.
            new = _insert_ignore(conn, Arm, values, ["config_hash"])
            return new if new is not None else conn.scalar(select(Arm.id).where(Arm.config_hash == h))

    # -- episodes -------------------------------------------------------------
    def done_seeds(self, arm_id: int) -> set[int]:
        """Return the seeds of ``arm_id`` already stored with status 'ok'."""
        with self.session() as s:
            return set(s.scalars(select(Episode.seed).where(Episode.arm_id == arm_id, Episode.status == "ok")))

    def tightest_by_seed(self, arm_id: int) -> dict[int, float | None]:
        """Return each ok episode's tightest simultaneous clearance (m) by seed: hazard at eps iff <= eps."""
        with self.session() as s:
            rows = s.execute(select(Episode.seed, Episode.tightest_clearance_m)
                             .where(Episode.arm_id == arm_id, Episode.status == "ok"))
            return {int(seed): tight for seed, tight in rows}

    def record(self, run_id: int, arm_id: int, rec: EpisodeRecord) -> bool:
        """Store one episode and all its steps in one transaction; return False if already stored ok.

        An earlier error row for the same (arm, seed) is replaced, so a rerun
        retries failed episodes; the episode is either wholly present or absent.
        An (arm, seed) that another writer (a second command sharing an arm)
        stored first is skipped, never an error: both ran the same episode.
        """
        with write_transaction(self.engine, self.display_url) as conn:
            prev = conn.execute(
                select(Episode.id, Episode.status).where(Episode.arm_id == arm_id, Episode.seed == rec.seed)
            ).first()
            if prev is not None:
                if prev.status == "ok":
                    return False
                conn.execute(delete(PredicateActivation).where(PredicateActivation.episode_id == prev.id))
                conn.execute(delete(StepClearance).where(StepClearance.episode_id == prev.id))
                conn.execute(delete(Step).where(Step.episode_id == prev.id))
                conn.execute(delete(Episode).where(Episode.id == prev.id))
            tight = rec.tightest_clearance_m
            ep_id = _insert_ignore(conn, Episode, dict(
                arm_id=arm_id, run_id=run_id, seed=int(rec.seed), status=rec.status, error=rec.error,
                success=None if rec.success is None else bool(rec.success), steps=rec.steps,
                interventions=rec.interventions, contact_steps=rec.contact_steps,
                tightest_clearance_m=tight, n_modules=rec.n_modules, wall_s=rec.wall_s,
                forecast_err_median_m=rec.forecast_err_median_m, forecast_err_p90_m=rec.forecast_err_p90_m,
                inherited_steps=int(rec.inherited_steps), tightest_contact_m=rec.tightest_contact_m,
            ), ["arm_id", "seed"])
            if ep_id is None:
                return False
            if rec.steps:
                _insert_many(conn, Step, STEP_COLUMNS, _step_rows(ep_id, rec))
                _insert_many(conn, StepClearance, CLEARANCE_COLUMNS, _clearance_rows(ep_id, rec))
            if rec.activations:
                conn.execute(insert(PredicateActivation), [
                    {"episode_id": ep_id, "predicate": p, "margin_m": float(m), "active_steps": int(n)}
                    for (p, m), n in sorted(rec.activations.items())
                ])
        return True


def _insert_ignore(conn: Connection, model, values: dict, keys: list[str]) -> int | None:
    """Insert one row and return its id, or None if a row with the same ``keys`` exists (nothing is written)."""
    if conn.dialect.name in ("sqlite", "postgresql"):
        dialect_insert = sqlite.insert if conn.dialect.name == "sqlite" else postgresql.insert
        stmt = dialect_insert(model).values(**values).on_conflict_do_nothing(index_elements=keys).returning(model.id)
        return conn.execute(stmt).scalar()
    try:
        with conn.begin_nested():
            return conn.execute(insert(model).values(**values)).inserted_primary_key[0]
    except IntegrityError:
        return None


def _insert_many(conn: Connection, model, cols: tuple[str, ...], rows: list[tuple]) -> None:
    """Insert ``rows`` (tuples in the order of ``cols``) in the connection's transaction.

    An episode is hundreds of step rows and twice as many clearance rows, and
    the process that stores them shares the machine with the workers that
    simulate: the rows go the cheapest way each driver offers. On SQLite
    that is the driver's own executemany on plain tuples (SQLAlchemy's
    per-row processing cost about three times as much; the stored values are
    the same: Python bools are stored as the integers 1 and 0 either way);
    on PostgreSQL through psycopg 3, COPY, several times faster than batched
    INSERTs, where one driver stores what a whole cluster simulates.
    """
    if not rows:
        return
    names = ", ".join(f'"{c}"' for c in cols)  # the models' own column names, never user input
    table = model.__tablename__
    if conn.dialect.name == "sqlite":
        conn.connection.driver_connection.executemany(
            f'INSERT INTO "{table}" ({names}) VALUES ({", ".join("?" * len(cols))})', rows)
        return
    if conn.dialect.name == "postgresql" and conn.dialect.driver == "psycopg":
        with conn.connection.driver_connection.cursor() as cur:
            with cur.copy(f'COPY "{table}" ({names}) FROM STDIN') as copy:
                for r in rows:
                    copy.write_row(r)
        return
    conn.execute(insert(model), [dict(zip(cols, r)) for r in rows])


def _process_alive(pid: int, started_at: datetime | None) -> bool:
    """Return whether ``pid`` may still be the process that started a run at ``started_at`` (UTC)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # it exists, owned by someone else
    except (OverflowError, ValueError):
        return False
    # Pids are reused (in containers, within minutes): a process that began
    # after the run did cannot be the run's.
    began = _process_start(pid)
    if began is not None and started_at is not None and began > started_at + timedelta(seconds=2):
        return False
    return True


def _process_start(pid: int) -> datetime | None:
    """Return when process ``pid`` started (naive UTC), from /proc; None where there is no /proc."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        ticks = int(stat.rsplit(")", 1)[1].split()[19])  # field 22, starttime, after "pid (comm)"
        btime = next(int(line.split()[1]) for line in Path("/proc/stat").read_text().splitlines() if line.startswith("btime "))
        hz = os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return None
    return datetime.fromtimestamp(btime + ticks / hz, timezone.utc).replace(tzinfo=None)


STEP_COLUMNS = ("episode_id", "t", "payload_x_m", "payload_y_m", "payload_z_m", "rejected", "fallback", "slack_m", "contact",
                "cmd_dx", "cmd_dy", "cmd_dz", "exec_dx", "exec_dy", "exec_dz", "fallback_held", "no_direction")
CLEARANCE_COLUMNS = ("episode_id", "t", "module", "terminal", "true_m", "seen_m")


def _step_rows(ep_id: int, rec: EpisodeRecord) -> list[tuple]:
    p, c, x = rec.payload_pos.tolist(), rec.cmd.tolist(), rec.exec.tolist()
    rej, con = rec.rejected.tolist(), rec.contact.tolist()
    fb, sl = rec.fallback.tolist(), rec.slack.tolist()
    held = rec.held.tolist() if rec.held is not None else [None] * rec.steps
    nod = rec.no_direction.tolist() if rec.no_direction is not None else [None] * rec.steps
    return [
        (ep_id, t, p[t][0], p[t][1], p[t][2], bool(rej[t]), fb[t], None if sl[t] != sl[t] else sl[t], bool(con[t]),
         c[t][0], c[t][1], c[t][2], x[t][0], x[t][1], x[t][2],
         None if held[t] is None else bool(held[t]), None if nod[t] is None else bool(nod[t]))
        for t in range(rec.steps)
    ]


def _clearance_rows(ep_id: int, rec: EpisodeRecord) -> list[tuple]:
    tr, se = rec.true_clearance.tolist(), rec.seen_clearance.tolist()
    return [
        (ep_id, t, m, j, tr[t][m][j], se[t][m][j])
        for t in range(len(tr))
        for m in range(len(tr[t]))
        for j in (0, 1)
    ]


def open_store(db: str | os.PathLike | None = None, create: bool = True, readonly: bool = False) -> Store:
    """Return the store at ``db`` (path or URL; default $TWOTERM_DB or ./twoterm.db), created at head if new.

    A writing store first marks runs whose process died as interrupted. A
    ``readonly`` store writes nothing (not even pragmas) and works on a
    read-only directory or filesystem; it needs an existing database.
    """
    store = Store(open_engine(db, create=create and not readonly, readonly=readonly), database_url(db))
    if not readonly:
        store.mark_stale_runs()
    return store
