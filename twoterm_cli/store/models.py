"""SQLAlchemy models: the public schema (docs/schema.md). Lengths in metres, columns named *_m."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import Boolean, DateTime, Float, ForeignKey, Integer, MetaData, String, Text, UniqueConstraint
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

#: Constraint names on servers other than SQLite, so that a later migration can
#: address a key by the same name on any of them (PostgreSQL's own defaults
#: differ from other servers'). SQLite databases keep the unnamed keys they were
#: always created with (migrations/env.py); the index names are SQLAlchemy's default.
NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class Run(Base):
    """One invocation of a twoterm command."""

    __tablename__ = "runs"
    id: Mapped[int] = mapped_column(primary_key=True)
    command: Mapped[str] = mapped_column(String(64))
    argv: Mapped[str] = mapped_column(Text)  # JSON list
    started_at: Mapped[datetime] = mapped_column(DateTime)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime)
    status: Mapped[str] = mapped_column(String(16))  # running | finished | interrupted | failed
    package_version: Mapped[str] = mapped_column(String(32))
    host: Mapped[str] = mapped_column(String(255))
    pid: Mapped[int | None] = mapped_column(Integer)  # the process that ran it (stale-run detection)
    # What produced it (store/provenance.py, schema 0005); NULL for runs stored before: read as "unknown".
    git_commit: Mapped[str | None] = mapped_column(String(64))  # HEAD of twoterm's checkout, "-dirty" if changed
    python_version: Mapped[str | None] = mapped_column(String(64))
    numpy_version: Mapped[str | None] = mapped_column(String(64))
    mujoco_version: Mapped[str | None] = mapped_column(String(64))
    robosuite_version: Mapped[str | None] = mapped_column(String(64))
    torch_version: Mapped[str | None] = mapped_column(String(64))
    numba_version: Mapped[str | None] = mapped_column(String(255))  # with llvmlite's and the CPU it compiles for
    libero_versions: Mapped[str | None] = mapped_column(Text)
    cpu_model: Mapped[str | None] = mapped_column(String(255))
    cpu_flags: Mapped[str | None] = mapped_column(Text)  # SIMD flags of /proc/cpuinfo, sorted
    numpy_simd: Mapped[str | None] = mapped_column(Text)  # CPU features numpy's dispatch found
    blas: Mapped[str | None] = mapped_column(Text)  # library version kernel threading, as threadpoolctl sees it
    os: Mapped[str | None] = mapped_column(String(255))
    numerics_env: Mapped[str | None] = mapped_column(Text)  # OPENBLAS_CORETYPE=... and the like, when set
    executor: Mapped[str | None] = mapped_column(String(16))
    workers: Mapped[int | None] = mapped_column(Integer)


class Arm(Base):
    """One full filter/workcell/policy configuration; predicate 'none' is the unfiltered arm."""

    __tablename__ = "arms"
    id: Mapped[int] = mapped_column(primary_key=True)
    config_hash: Mapped[str] = mapped_column(String(64), unique=True)
    workcell: Mapped[str] = mapped_column(String(255))
    policy: Mapped[str] = mapped_column(String(255))
    predicate: Mapped[str] = mapped_column(String(32))
    margin_m: Mapped[float | None] = mapped_column(Float)
    floor_m: Mapped[float | None] = mapped_column(Float)
    fallback: Mapped[str | None] = mapped_column(String(32))
    horizon: Mapped[int] = mapped_column(Integer)
    noise_kind: Mapped[str] = mapped_column(String(16))
    noise_sigma_m: Mapped[float] = mapped_column(Float)
    config_json: Mapped[str] = mapped_column(Text)  # the whole identity: ArmConfig.to_json()
    workcell_digest: Mapped[str | None] = mapped_column(String(64))  # digest of the resolved workcell content
    max_steps: Mapped[int | None] = mapped_column(Integer)  # effective cap on control steps per episode
    backend: Mapped[str | None] = mapped_column(String(32))  # the stepping path (robosuite, lean)
    policy_digest: Mapped[str | None] = mapped_column(String(64))  # checkpoint content hash; '' for scripted


class Episode(Base):
    """One episode of one arm at one seed."""

    __tablename__ = "episodes"
    __table_args__ = (UniqueConstraint("arm_id", "seed", name="uq_episodes_arm_seed"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    arm_id: Mapped[int] = mapped_column(ForeignKey("arms.id"), index=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), index=True)
    seed: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(8))  # ok | error
    error: Mapped[str | None] = mapped_column(Text)
    success: Mapped[bool | None] = mapped_column(Boolean)
    steps: Mapped[int] = mapped_column(Integer)
    interventions: Mapped[int] = mapped_column(Integer)
    contact_steps: Mapped[int] = mapped_column(Integer)
    tightest_clearance_m: Mapped[float | None] = mapped_column(Float)  # min over steps and pairs of the larger clearance
    n_modules: Mapped[int] = mapped_column(Integer)
    wall_s: Mapped[float | None] = mapped_column(Float)
    forecast_err_median_m: Mapped[float | None] = mapped_column(Float)  # one-step forecast error while carried
    forecast_err_p90_m: Mapped[float | None] = mapped_column(Float)
    inherited_steps: Mapped[int] = mapped_column(Integer, default=0, server_default="0")  # taken from a shared trunk
    tightest_contact_m: Mapped[float | None] = mapped_column(Float)  # tightest clearance over steps in contact


class Step(Base):
    """One control step of one episode."""

    __tablename__ = "steps"
    episode_id: Mapped[int] = mapped_column(ForeignKey("episodes.id", ondelete="CASCADE"), primary_key=True)
    t: Mapped[int] = mapped_column(Integer, primary_key=True)
    payload_x_m: Mapped[float] = mapped_column(Float)
    payload_y_m: Mapped[float] = mapped_column(Float)
    payload_z_m: Mapped[float] = mapped_column(Float)
    rejected: Mapped[bool] = mapped_column(Boolean)
    fallback: Mapped[str | None] = mapped_column(String(32))
    slack_m: Mapped[float | None] = mapped_column(Float)
    contact: Mapped[bool] = mapped_column(Boolean)
    cmd_dx: Mapped[float] = mapped_column(Float)
    cmd_dy: Mapped[float] = mapped_column(Float)
    cmd_dz: Mapped[float] = mapped_column(Float)
    exec_dx: Mapped[float] = mapped_column(Float)
    exec_dy: Mapped[float] = mapped_column(Float)
    exec_dz: Mapped[float] = mapped_column(Float)
    fallback_held: Mapped[bool | None] = mapped_column(Boolean)  # the fallback found nothing admissible and held
    no_direction: Mapped[bool | None] = mapped_column(Boolean)  # barrier projection: no correction met the slack


class StepClearance(Base):
    """Clearance from the payload to one terminal at one step: true geometry and what the filter saw."""

    __tablename__ = "step_clearances"
    episode_id: Mapped[int] = mapped_column(ForeignKey("episodes.id", ondelete="CASCADE"), primary_key=True)
    t: Mapped[int] = mapped_column(Integer, primary_key=True)
    module: Mapped[int] = mapped_column(Integer, primary_key=True)
    terminal: Mapped[int] = mapped_column(Integer, primary_key=True)
    true_m: Mapped[float] = mapped_column(Float)
    seen_m: Mapped[float] = mapped_column(Float)


class PredicateActivation(Base):
    """Offline occupancy: steps of an episode where a predicate would have rejected the policy's command."""

    __tablename__ = "predicate_activations"
    episode_id: Mapped[int] = mapped_column(ForeignKey("episodes.id", ondelete="CASCADE"), primary_key=True)
    predicate: Mapped[str] = mapped_column(String(32), primary_key=True)
    margin_m: Mapped[float] = mapped_column(Float, primary_key=True)
    active_steps: Mapped[int] = mapped_column(Integer)
