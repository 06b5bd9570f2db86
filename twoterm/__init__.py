"""twoterm: runtime safety filtering around two-terminal hazards, as a library.

This is the stable public surface (docs/library.md): every name in
``__all__`` keeps its meaning across releases; anything reached through
``twoterm_cli`` directly is internal and may move. Importing ``twoterm`` loads
numpy and MuJoCo's Python bindings, never robosuite: robosuite is imported
only when a workcell is built.

- the filter core (pure numpy): predicates, fallbacks, :class:`RuntimeFilter`,
  the geometry-query protocol :class:`Geometry`, the analytic :class:`BoxWorld`,
  sensing bias, and the registries that give predicates and fallbacks names;
- episodes: workcells, policies, :func:`run_episode`, an arm's whole identity
  (:class:`ArmConfig`) and what it builds;
- experiments and studies: :class:`Settings`, the ``experiments`` planners,
  :func:`run_plan`;
- the results store: :func:`open_store`, read-only :func:`connect` (for
  pandas) and :func:`query`, :func:`load_arms`, McNemar, what produced a run
  (:class:`Provenance`) and two databases compared (:func:`compare_databases`); episode videos
  (:func:`render_video`, extra ``render``);
- Gymnasium (optional extra ``gym``): :mod:`twoterm.gym` holds the
  environment and :class:`~twoterm.gym.SafetyFilterWrapper`; the environment
  ids are registered when that module is imported.
"""

from __future__ import annotations

from twoterm_cli import __version__
from twoterm_cli.running import experiments
from twoterm_cli.arms import ArmConfig
from twoterm_cli.control import FORECAST_GAIN_M
from twoterm_cli.running.build import make_fallback, make_filter, make_noise, make_predicate
from twoterm_cli.rollout.episodes import EpisodeResult, run_episode
from twoterm_cli.errors import InputError, PolicyFailure, SimulationFailure, StoreError, TwotermError, UnknownName
from twoterm_cli.running.experiments import Settings, load_protocol, plan_study, run_plan, run_study
from twoterm_cli.filter import (
    CONTACT,
    TERMINALS,
    BarrierProjection,
    Box,
    BoxWorld,
    Composite,
    Conjunctive,
    ContactMonitor,
    Decision,
    Declared,
    FallbackBase,
    FallbackRecord,
    GapBox,
    Geometry,
    Hold,
    MidpointKeepOut,
    Predicate,
    Retreat,
    RuntimeFilter,
    SampledSearch,
    SingleTerminal,
    SlowDown,
    TwoSite,
    param,
)
from twoterm_cli.filter.registry import fallback as fallback_entry
from twoterm_cli.filter.registry import predicate as predicate_entry
from twoterm_cli.filter.registry import register_fallback, register_predicate
from twoterm_cli.policies.base import Policy
from twoterm_cli.policies.registry import make_policy
from twoterm_cli.rollout.records import EpisodeRecord
from twoterm_cli.results.report.agreement import Agreement, compare_databases
from twoterm_cli.results.report.data import ArmData, EpisodeSummary, load_arms
from twoterm_cli.seeds import LAYOUT_STREAM, NOISE_STREAM, episode_rng
from twoterm_cli.providers.sensing import BiasedGeometry, SensingNoise
from twoterm_cli.results.stats import mcnemar_exact
from twoterm_cli.store import Store, open_store
from twoterm_cli.store.engine import connect_readonly as _connect_readonly
from twoterm_cli.store.provenance import Provenance
from twoterm_cli.store.readonly import query
from twoterm_cli.results.video import render_video
from twoterm_cli.workcells.env import Observation, Workcell
from twoterm_cli.workcells.spec import WorkcellSpec, builtin_names as builtin_workcells, load as load_workcell


def connect(db: str = "twoterm.db"):
    """Return a read-only ``sqlite3`` connection to the results file ``db`` (for pandas, or any DB-API reader).

    Nothing can be written through it, and no ``-wal``/``-shm`` file is left
    behind; see docs/schema.md for the tables and the views ``arm_summary``
    and ``episode_pair_clearance``.
    """
    from pathlib import Path

    path = Path(db)
    if not path.is_file():
        raise StoreError(f"no database at {path}")
    return _connect_readonly(path)


__all__ = [
    # filter core
    "Predicate", "Conjunctive", "TwoSite", "Composite", "SingleTerminal", "MidpointKeepOut", "GapBox", "ContactMonitor",
    "Hold", "Retreat", "SampledSearch", "BarrierProjection", "SlowDown", "FallbackRecord", "RuntimeFilter", "Decision",
    "Declared", "FallbackBase", "param",
    "FORECAST_GAIN_M", "Geometry", "TERMINALS", "CONTACT", "Box", "BoxWorld", "SensingNoise", "BiasedGeometry",
    "register_predicate", "register_fallback", "predicate_entry", "fallback_entry",
    # episodes
    "ArmConfig", "Workcell", "WorkcellSpec", "Observation", "load_workcell", "builtin_workcells", "Policy", "make_policy",
    "run_episode", "EpisodeResult", "EpisodeRecord", "make_filter", "make_predicate", "make_fallback", "make_noise",
    "episode_rng", "LAYOUT_STREAM", "NOISE_STREAM",
    # experiments and studies
    "experiments", "Settings", "run_plan", "load_protocol", "plan_study", "run_study",
    # results
    "Store", "open_store", "connect", "query", "load_arms", "ArmData", "EpisodeSummary", "mcnemar_exact", "render_video",
    "compare_databases", "Agreement", "Provenance",
    # errors
    "TwotermError", "InputError", "StoreError", "SimulationFailure", "PolicyFailure", "UnknownName",
    "__version__",
]
