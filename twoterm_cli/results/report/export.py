"""A tidy per-episode export: one row per arm and episode, every arm parameter a column (``twoterm export``).

Each row joins an episode to its arm's whole identity (the report's human
labels beside the stored parameters, lengths in millimetres) and to what the
stored per-step clearances say at one hazard allowance ε:

- ``hazard``: the episode had at least one hazard event, i.e. the tightest
  simultaneous clearance ``min_t min_m max_j d_{m,j}(t) <= ε`` (the report's
  rule, from ``episodes.tightest_clearance_m``);
- ``cost_t = 1[min_m max_j d_{m,j}(t) <= ε]`` per control step t, on true
  geometry, at the state the step's decision was made on (before its action;
  the state after the last action is not stored): some module's pair has both
  terminals within ε. ``hazard_steps`` counts those steps (the hazard's
  duration in control steps, 20 per second) and ``cost_return`` is the
  undiscounted sum of ``cost_t`` over the episode, safety-gymnasium's episode
  cost; with this 0/1 cost the two are equal by definition, and ``hazard`` is
  ``hazard_steps > 0``.

Rows are streamed: the per-step sums are computed by the database, grouped
per episode, and rows are written as they are read, so an export never holds
a database's step rows in memory. Parquet needs pyarrow (extra ``parquet``).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Iterator

from sqlalchemy import func, select

from ...arms import ArmConfig, canonical_json
from ...control import CONTROL_FREQ
from ...errors import InputError
from ...policies.registry import label as policy_label
from ...store import Arm, Episode, StepClearance, Store
from ...store.engine import wrap_db_errors
from .data import ArmData
from .tables import filter_label, stored_spec

FORMATS = ("csv", "parquet")
#: Rows per Parquet row group (and per fetch from the database).
BATCH_ROWS = 4096


class ExportDependencyMissing(InputError):
    """Parquet output needs pyarrow, which is not installed (extra 'parquet')."""


@dataclass(frozen=True)
class ExportResult:
    """What :func:`write_export` wrote."""

    path: Path | None  # None: written to a stream
    format: str
    rows: int
    arms: int
    columns: list[str]


def _mm(x_m: float | None) -> float | None:
    # As the report's CSVs: millimetres, rounded to a nanometre so 0.02 m reads 20, not 20.000000000000004.
    return None if x_m is None else round(x_m * 1000, 6)


def _cell(v):
    """Return a parameter as a scalar column value: lists and dicts become canonical JSON."""
    return canonical_json(v) if isinstance(v, (list, dict, tuple)) else v


def _condition(c: ArmConfig) -> str | None:
    spec = stored_spec(c)
    return spec.condition if spec else None


#: The episode columns, after the arm's, with their Parquet types.
EPISODE_COLUMNS: dict[str, str] = {
    "run_id": "int64", "seed": "int64", "status": "string", "error": "string", "success": "bool", "steps": "int64",
    "interventions": "int64", "intervention_rate": "float64", "contact_steps": "int64", "inherited_steps": "int64",
    "tightest_clearance_mm": "float64", "tightest_contact_mm": "float64", "allowance_mm": "float64",
    "hazard": "bool", "hazard_steps": "int64", "hazard_s": "float64", "first_hazard_step": "int64",
    "cost_return": "float64", "wall_s": "float64",
}


#: The arm columns of every arm, with their Parquet types; fallback_* and extra_* columns take theirs from their values.
ARM_COLUMN_TYPES: dict[str, str] = {
    "arm_id": "int64", "arm_label": "string", "policy_label": "string", "workcell": "string", "condition": "string",
    "config_hash": "string", "predicate": "string", "margin_mm": "float64", "floor_mm": "float64", "fallback": "string",
    "horizon": "int64", "forecast_gain": "string", "noise_kind": "string", "noise_sigma_mm": "float64",
    "policy": "string", "policy_digest": "string", "max_steps": "int64", "backend": "string",
    "workcell_digest": "string", "sim_version": "string",
}


def arm_columns(arm_id: int, c: ArmConfig) -> dict:
    """Return an arm's export columns: its labels as the report writes them, then every stored parameter."""
    row = {
        "arm_id": arm_id, "arm_label": filter_label(ArmData(arm_id, c, {})), "policy_label": policy_label(c.policy, c.workcell),
        "workcell": c.workcell, "condition": _condition(c), "config_hash": c.config_hash,
        "predicate": c.predicate, "margin_mm": _mm(c.margin_m), "floor_mm": _mm(c.floor_m), "fallback": c.fallback,
    }
    for k, v in sorted(c.fallback_params.items()):
        row[f"fallback_{k}"] = _cell(v)
    row.update({
        "horizon": c.horizon, "forecast_gain": _cell(c.forecast_gain), "noise_kind": c.noise_kind,
        "noise_sigma_mm": _mm(c.noise_sigma_m), "policy": c.policy, "policy_digest": c.policy_digest or None,
        "max_steps": c.max_steps, "backend": c.backend, "workcell_digest": c.workcell_digest or None,
        "sim_version": c.sim_version,
    })
    for k, v in sorted(c.extra.items()):
        row[f"extra_{k}"] = _cell(v)
    return row


def _select_arms(store: Store, workcell: str | None, policy: str | None, arm_ids: list[int] | None) -> list[tuple[int, ArmConfig]]:
    given = [(Arm.workcell, workcell), (Arm.policy, policy)]
    q = select(Arm.id, Arm.config_json).where(*(col == v for col, v in given if v)).order_by(Arm.id)
    if arm_ids is not None:
        q = q.where(Arm.id.in_(list(arm_ids)))
    with store.engine.connect() as conn, wrap_db_errors(store.display_url):
        return [(i, ArmConfig.from_json(j)) for i, j in conn.execute(q)]


def _hazard_steps_query(ids: list[int], allowance_m: float):
    """Return (episode_id, hazard_steps, first_hazard_step) per episode with a step within the allowance.

    Per (episode, step, module) the pair's larger true clearance; a step
    counts once however many of its module pairs are within the allowance.
    """
    sc = StepClearance
    eps_of_arms = select(Episode.id).where(Episode.arm_id.in_(ids))
    pair = (select(sc.episode_id, sc.t, func.max(sc.true_m).label("pair_m"))
            .where(sc.episode_id.in_(eps_of_arms)).group_by(sc.episode_id, sc.t, sc.module).subquery())
    hit = (select(pair.c.episode_id, pair.c.t).where(pair.c.pair_m <= allowance_m)
           .group_by(pair.c.episode_id, pair.c.t).subquery())
    return (select(hit.c.episode_id, func.count().label("hazard_steps"), func.min(hit.c.t).label("first_hazard_step"))
            .group_by(hit.c.episode_id).subquery())


def export_columns(arms: list[tuple[int, ArmConfig]]) -> list[str]:
    """Return the export's column names for these arms: every arm's columns, each fallback's and policy option's
    parameters (fallback_*, extra_*: the union over the arms, sorted) in their places, then the episode's."""
    extra: set[str] = set()
    for i, c in arms:
        extra |= {k for k in arm_columns(i, c) if k not in ARM_COLUMN_TYPES}
    fixed = list(ARM_COLUMN_TYPES)
    at = fixed.index("fallback") + 1
    return (fixed[:at] + sorted(k for k in extra if k.startswith("fallback_")) + fixed[at:]
            + sorted(k for k in extra if k.startswith("extra_")) + list(EPISODE_COLUMNS))


def _check_allowance(allowance_m: float) -> None:
    if isinstance(allowance_m, bool) or not (isinstance(allowance_m, (int, float)) and math.isfinite(allowance_m)
                                             and allowance_m >= 0):
        raise InputError(f"the allowance must be a finite number >= 0 m, got {allowance_m!r}")


def iter_episode_rows(store: Store, allowance_m: float, arms: list[tuple[int, ArmConfig]]) -> Iterator[dict]:
    """Yield one dict per stored episode of ``arms`` (ordered by arm id, then seed), scored at ``allowance_m``.

    ``hazard``, ``hazard_steps``, ``first_hazard_step`` and ``cost_return``
    are None for an episode that ended in a simulation error (its steps, if
    any, are not an episode's outcome).
    """
    _check_allowance(allowance_m)
    if not arms:
        return
    by_id = {i: arm_columns(i, c) for i, c in arms}
    hz = _hazard_steps_query(list(by_id), allowance_m)
    e = Episode
    q = (select(e.arm_id, e.run_id, e.seed, e.status, e.error, e.success, e.steps, e.interventions, e.contact_steps,
                e.inherited_steps, e.tightest_clearance_m, e.tightest_contact_m, e.wall_s,
                hz.c.hazard_steps, hz.c.first_hazard_step)
         .outerjoin(hz, hz.c.episode_id == e.id)
         .where(e.arm_id.in_(list(by_id))).order_by(e.arm_id, e.seed))
    with store.engine.connect() as conn, wrap_db_errors(store.display_url):
        result = conn.execution_options(stream_results=True, yield_per=BATCH_ROWS).execute(q)
        for (arm_id, run_id, seed, status, error, success, steps, interv, contact, inherited, tight, tight_contact,
             wall, n_hz, first) in result:
            ok = status == "ok"
            n_hz = int(n_hz or 0)
            yield {
                **by_id[arm_id], "run_id": run_id, "seed": seed, "status": status, "error": error,
                "success": None if success is None else bool(success), "steps": steps, "interventions": interv,
                "intervention_rate": interv / steps if steps else None, "contact_steps": contact,
                "inherited_steps": inherited, "tightest_clearance_mm": _mm(tight),
                "tightest_contact_mm": _mm(tight_contact), "allowance_mm": _mm(allowance_m),
                "hazard": (tight is not None and tight <= allowance_m) if ok else None,
                "hazard_steps": n_hz if ok else None, "hazard_s": n_hz / CONTROL_FREQ if ok else None,
                "first_hazard_step": first if ok else None, "cost_return": float(n_hz) if ok else None,
                "wall_s": wall,
            }


def _csv_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"  # what pandas and DuckDB read as booleans
    if isinstance(v, float):
        return repr(v)  # every digit: the CSV and the Parquet file hold the same numbers
    return str(v)


def _write_csv(rows: Iterator[dict], columns: list[str], stream: IO[str]) -> int:
    w = csv.writer(stream, lineterminator="\n")
    w.writerow(columns)
    n = 0
    for r in rows:
        w.writerow([_csv_value(r.get(k)) for k in columns])
        n += 1
    return n


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ExportDependencyMissing("Parquet output needs pyarrow: pip install 'twoterm[parquet]' (or use --format csv)") from None
    return pa, pq


def _arrow_type(pa, values: list):
    """Return the Arrow type of an arm parameter column from its values over the arms (None: missing)."""
    present = [v for v in values if v is not None]
    if not present:
        return pa.string()
    if all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def _write_parquet(rows: Iterator[dict], columns: list[str], arms: list[tuple[int, ArmConfig]], path: Path) -> int:
    pa, pq = _pyarrow()
    arm_rows = [arm_columns(i, c) for i, c in arms]
    named = {"float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_(), "string": pa.string()}
    types = {k: named[t] for k, t in {**ARM_COLUMN_TYPES, **EPISODE_COLUMNS}.items()}
    for k in columns:
        if k not in types:
            types[k] = _arrow_type(pa, [r.get(k) for r in arm_rows])
    # A parameter column of mixed kinds is text in both formats.
    schema = pa.schema([(k, types[k]) for k in columns])
    strings = {k for k in columns if types[k] == pa.string() and k.startswith(("fallback_", "extra_"))}

    def batch(buf: list[dict]):
        return pa.record_batch([[(None if r.get(k) is None else _csv_value(r[k])) if k in strings else r.get(k)
                                 for r in buf] for k in columns], schema=schema)

    n = 0
    with pq.ParquetWriter(str(path), schema) as w:
        buf: list[dict] = []
        for r in rows:
            buf.append(r)
            if len(buf) >= BATCH_ROWS:
                w.write_batch(batch(buf))
                n += len(buf)
                buf = []
        if buf or n == 0:
            w.write_batch(batch(buf))
            n += len(buf)
    return n


def write_export(store: Store, allowance_m: float, out: str | Path | IO[str], fmt: str = "csv",
                 workcell: str | None = None, policy: str | None = None, arm_ids: list[int] | None = None) -> ExportResult:
    """Write the per-episode export of the matching arms to ``out`` (a path, or a text stream for CSV); return what was written.

    ``fmt`` is 'csv' or 'parquet' (Parquet needs a path and pyarrow). A
    file is written whole or not at all: it is built beside ``out`` and
    moved into place at the end.
    """
    _check_allowance(allowance_m)  # before a header or a file is written
    if fmt not in FORMATS:
        raise InputError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if fmt == "parquet":
        if not isinstance(out, (str, Path)):
            raise InputError("Parquet output needs a file: give --out FILE.parquet")
        _pyarrow()  # before reading anything: a missing dependency is the first thing to say
    arms = _select_arms(store, workcell, policy, arm_ids)
    columns = export_columns(arms)
    rows = iter_episode_rows(store, allowance_m, arms)
    if not isinstance(out, (str, Path)):
        n = _write_csv(rows, columns, out)
        return ExportResult(None, fmt, n, len(arms), columns)
    path = Path(out)
    if not path.parent.is_dir():
        raise InputError(f"--out {str(path)!r}: no directory {str(path.parent)!r}")
    part = path.with_name(path.name + ".part")
    try:
        if fmt == "csv":
            with open(part, "w", newline="", encoding="utf-8") as f:
                n = _write_csv(rows, columns, f)
        else:
            n = _write_parquet(rows, columns, arms, part)
        part.replace(path)
    finally:
        part.unlink(missing_ok=True)
    return ExportResult(path, fmt, n, len(arms), columns)
