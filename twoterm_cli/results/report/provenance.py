"""Where a report's numbers were computed: the runs that stored its episodes, grouped by build and machine.

The report writes this as provenance.json beside the tables and as the last
section of index.html. Episodes computed by different builds or machines
may differ in the last digits or, for a few filtered episodes, in outcome
(docs/guarantees.md), so a report drawn from more than one says so.
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass

from sqlalchemy import func, select

from ...store import Episode, Run, Store
from ...store.provenance import SCHEDULING, Provenance, by_build

#: Rows of the index page's provenance table: (Provenance field, label).
_FIELDS = (("twoterm", "twoterm"), ("git_commit", "git commit"), ("python", "Python"), ("numpy", "numpy"),
           ("mujoco", "MuJoCo"), ("robosuite", "robosuite"), ("torch", "torch"), ("numba", "numba"), ("libero", "LIBERO packages"),
           ("cpu_model", "CPU"), ("cpu_flags", "CPU SIMD flags"), ("numpy_simd", "numpy SIMD (dispatch)"),
           ("blas", "BLAS"), ("numerics_env", "numerics environment"), ("os", "OS"))


@dataclass(frozen=True)
class RunInfo:
    """One run that stored episodes of the report's arms."""

    id: int
    command: str
    episodes: int  # ok episodes of the report's arms this run stored
    provenance: Provenance


@dataclass(frozen=True)
class ReportProvenance:
    """The runs behind a report, grouped by what can change a number."""

    runs: tuple[RunInfo, ...]

    @property
    def builds(self) -> list[tuple[Provenance, list[int]]]:
        """Return (provenance of the first run, run ids) per distinct build and machine."""
        return by_build({r.id: r.provenance for r in self.runs})

    @property
    def differ(self) -> bool:
        """Return whether the episodes come from more than one build or machine."""
        return len(self.builds) > 1

    def warning(self) -> str | None:
        """Return the one-line warning when the runs differ in provenance, else None."""
        if not self.differ:
            return None
        parts = [f"runs {', '.join(map(str, ids))}: {p.summary()}" for p, ids in self.builds]
        return (f"the episodes of this report were computed by {len(self.builds)} different builds or machines"
                f"{self._unrecorded()}; numbers may differ between them (docs/guarantees.md): " + " | ".join(parts))

    def _unrecorded(self) -> str:
        # Runs stored before schema 0005 may have run on the same build as the others: not known.
        return " (as far as recorded: some runs predate schema 0005)" if any(not p.recorded for p, _ in self.builds) else ""

    def to_json(self) -> str:
        """Return provenance.json: the builds (each with its runs and episode count) and every run; no timestamps."""
        episodes = {r.id: r.episodes for r in self.runs}
        builds = []
        for p, ids in self.builds:
            d = {k: v for k, v in p.to_dict().items() if k not in SCHEDULING}
            builds.append({"runs": ids, "episodes": sum(episodes[i] for i in ids), "provenance": d})
        doc = {
            "note": "What computed this report's episodes: one entry per build and machine (everything but the executor "
                    "and worker count, which change no stored number). 'unknown': not recorded (runs stored before "
                    "schema 0005) or not found. Compare two databases with `twoterm compare`.",
            "same_build": not self.differ,
            "builds": builds,
            "runs": [{"id": r.id, "command": r.command, "episodes": r.episodes, "executor": r.provenance.executor,
                      "workers": r.provenance.workers} for r in self.runs],
        }
        return json.dumps(doc, indent=1) + "\n"

    def to_html(self) -> str:
        """Return the index page's provenance section: a warning when builds differ, one column per build."""
        e = html.escape
        builds = self.builds
        cmd = {r.id: r for r in self.runs}
        head = "".join(f"<th>runs {e(', '.join(map(str, ids)))}</th>" for _, ids in builds)
        rows = [f"<tr><td>{e(label)}</td>" + "".join(f"<td>{e(str(getattr(p, name)) or '-')}</td>" for p, _ in builds) + "</tr>"
                for name, label in _FIELDS]
        rows.append("<tr><td>episodes</td>" + "".join(f"<td>{sum(cmd[i].episodes for i in ids)}</td>" for _, ids in builds) + "</tr>")
        sched = "; ".join(f"run {r.id} ({e(r.command)}): {e(r.provenance.executor)}, "
                          f"{r.provenance.workers if r.provenance.workers is not None else 'unknown'} workers" for r in self.runs)
        warn = (f'<p class="warn">The episodes come from {len(builds)} different builds or machines{e(self._unrecorded())}: numbers may differ '
                "between them in the last digits or, for a few filtered episodes, in outcome (docs/guarantees.md).</p>"
                if self.differ else "")
        return ('<section id="provenance"><h2>Provenance</h2>' + warn
                + "<p>What computed this report's episodes, as recorded in each run (provenance.json has the same). "
                  "'unknown': not recorded (a run stored before schema 0005) or not found.</p>"
                + f'<div class="scroll"><table id="table-provenance"><thead><tr><th></th>{head}</tr></thead>'
                + f"<tbody>{''.join(rows)}</tbody></table></div>"
                + f'<p class="files">executor and workers (they change no stored number): {sched}</p></section>')


def report_provenance(store: Store, arm_ids: list[int]) -> ReportProvenance:
    """Return the runs that stored ok episodes of ``arm_ids``, with their provenance and episode counts."""
    if not arm_ids:
        return ReportProvenance(())
    prov = store.run_provenance()
    with store.session() as s:
        counts = s.execute(select(Episode.run_id, Run.command, func.count()).join(Run, Run.id == Episode.run_id)
                           .where(Episode.arm_id.in_(list(arm_ids)), Episode.status == "ok")
                           .group_by(Episode.run_id, Run.command).order_by(Episode.run_id)).all()
    return ReportProvenance(tuple(RunInfo(int(i), c, int(n), prov[int(i)]) for i, c, n in counts))


__all__ = ["ReportProvenance", "RunInfo", "report_provenance"]
