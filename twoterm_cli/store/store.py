"""The store: runs, arms and the single-writer episode recording that resume relies on."""

from __future__ import annotations

import json
import math
import os
import socket
from contextlib import contextmanager
from datetime import datetime, timezone
from typing import Iterator

from sqlalchemy import Engine, delete, insert, select, update
from sqlalchemy.orm import Session

from .. import __version__
from ..arms import ArmConfig
from .engine import database_url, open_engine
from .models import Arm, Episode, PredicateActivation, Run, Step, StepClearance
from .records import EpisodeRecord


def _now() -> datetime:
    return datetime.now(timezone.utc).replace(tzinfo=None)


def _f(x: float) -> float | None:
    x = float(x)
    return None if math.isnan(x) else x


class Store:
    """A results database. One process writes episodes; any number may read."""

    def __init__(self, engine: Engine, url: str):
        self.engine = engine
        self.url = url

    @contextmanager
    def session(self) -> Iterator[Session]:
        """Yield a session that commits on success, rolls back on error, and always closes."""
        s = Session(self.engine, expire_on_commit=False)
        try:
            yield s
            s.commit()
        except BaseException:
            s.rollback()
            raise
        finally:
            s.close()

    # -- runs -----------------------------------------------------------------
    def start_run(self, command: str, argv: list[str]) -> int:
        """Return the id of a new run row with status 'running'."""
        with self.session() as s:
            run = Run(
                command=command, argv=json.dumps(list(argv)), started_at=_now(), finished_at=None,
                status="running", package_version=__version__, host=socket.gethostname(), pid=os.getpid(),
            )
            s.add(run)
            s.flush()
            return run.id

    def finish_run(self, run_id: int, status: str = "finished") -> None:
        """Mark a run finished (or interrupted, failed) now."""
        with self.session() as s:
            s.execute(update(Run).where(Run.id == run_id).values(status=status, finished_at=_now()))

    # -- arms -----------------------------------------------------------------
    def arm_id(self, arm: ArmConfig) -> int:
        """Return the id of ``arm``, inserting it if new (arms are keyed by config hash)."""
        h = arm.config_hash
        with self.session() as s:
            found = s.scalar(select(Arm.id).where(Arm.config_hash == h))
            if found is not None:
                return found
            row = Arm(
                config_hash=h, workcell=arm.workcell, policy=arm.policy, predicate=arm.predicate,
                margin_m=arm.margin_m, floor_m=arm.floor_m, fallback=arm.fallback, horizon=arm.horizon,
                noise_kind=arm.noise_kind, noise_sigma_m=arm.noise_sigma_m, config_json=arm.to_json(),
                workcell_digest=arm.workcell_digest, max_steps=arm.max_steps, backend=arm.backend,
                policy_digest=arm.policy_digest,
            )
            s.add(row)
            s.flush()
            return row.id

    # -- episodes -------------------------------------------------------------
    def done_seeds(self, arm_id: int) -> set[int]:
        """Return the seeds of ``arm_id`` already stored with status 'ok'."""
        with self.session() as s:
            return set(s.scalars(select(Episode.seed).where(Episode.arm_id == arm_id, Episode.status == "ok")))

    def record(self, run_id: int, arm_id: int, rec: EpisodeRecord) -> bool:
        """Store one episode and all its steps in one transaction; return False if already stored ok.

        An earlier error row for the same (arm, seed) is replaced, so a rerun
        retries failed episodes; the episode is either wholly present or absent.
        """
        with self.engine.begin() as conn:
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
            ep_id = conn.execute(
                insert(Episode).values(
                    arm_id=arm_id, run_id=run_id, seed=int(rec.seed), status=rec.status, error=rec.error,
                    success=None if rec.success is None else bool(rec.success), steps=rec.steps,
                    interventions=rec.interventions, contact_steps=rec.contact_steps,
                    tightest_clearance_m=tight, n_modules=rec.n_modules, wall_s=rec.wall_s,
                    forecast_err_median_m=rec.forecast_err_median_m, forecast_err_p90_m=rec.forecast_err_p90_m,
                    inherited_steps=int(rec.inherited_steps), tightest_contact_m=rec.tightest_contact_m,
                )
            ).inserted_primary_key[0]
            if rec.steps:
                conn.execute(insert(Step), _step_rows(ep_id, rec))
                conn.execute(insert(StepClearance), _clearance_rows(ep_id, rec))
            if rec.activations:
                conn.execute(insert(PredicateActivation), [
                    {"episode_id": ep_id, "predicate": p, "margin_m": float(m), "active_steps": int(n)}
                    for (p, m), n in sorted(rec.activations.items())
                ])
        return True


def _step_rows(ep_id: int, rec: EpisodeRecord) -> list[dict]:
    p, c, x = rec.payload_pos.tolist(), rec.cmd.tolist(), rec.exec.tolist()
    rej, con = rec.rejected.tolist(), rec.contact.tolist()
    fb, sl = rec.fallback.tolist(), rec.slack.tolist()
    held = rec.held.tolist() if rec.held is not None else [None] * rec.steps
    nod = rec.no_direction.tolist() if rec.no_direction is not None else [None] * rec.steps
    return [
        {
            "episode_id": ep_id, "t": t, "payload_x_m": p[t][0], "payload_y_m": p[t][1], "payload_z_m": p[t][2],
            "rejected": bool(rej[t]), "fallback": fb[t], "slack_m": None if sl[t] != sl[t] else sl[t],
            "contact": bool(con[t]), "cmd_dx": c[t][0], "cmd_dy": c[t][1], "cmd_dz": c[t][2],
            "exec_dx": x[t][0], "exec_dy": x[t][1], "exec_dz": x[t][2],
            "fallback_held": None if held[t] is None else bool(held[t]),
            "no_direction": None if nod[t] is None else bool(nod[t]),
        }
        for t in range(rec.steps)
    ]


def _clearance_rows(ep_id: int, rec: EpisodeRecord) -> list[dict]:
    tr, se = rec.true_clearance.tolist(), rec.seen_clearance.tolist()
    return [
        {"episode_id": ep_id, "t": t, "module": m, "terminal": j, "true_m": tr[t][m][j], "seen_m": se[t][m][j]}
        for t in range(len(tr))
        for m in range(len(tr[t]))
        for j in (0, 1)
    ]


def open_store(db: str | os.PathLike | None = None, create: bool = True) -> Store:
    """Return the store at ``db`` (path or URL; default $TWOTERM_DB or ./twoterm.db), created at head if new."""
    return Store(open_engine(db, create=create), database_url(db))
