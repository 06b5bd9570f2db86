"""A synthetic store shaped like the paper's frontier bench: crowded labels, coincident points, every fallback."""

from twoterm_cli.arms import ArmConfig
from twoterm_cli.results.report.layout import data_outside_axes, rates_outside, text_overlaps
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

WC = "frontier_bench"

#: (predicate, margin, floor, fallback) -> (successes, hazards) out of N, the shape of docs/paper_report's frontier:
#: labels a few hundredths apart ("10 mm"/"5 mm", "20/10 mm"/"20/5 mm"), a point coinciding with the unfiltered star
#: and two coinciding with each other.
N = 48
FRONTIER = {
    ("none", None, None, None): (36, 12),
    ("conjunctive", 0.005, None, "retreat"): (36, 12),  # the unfiltered arm's counts: coincides with the star
    ("conjunctive", 0.010, None, "retreat"): (36, 10),
    ("conjunctive", 0.020, None, "retreat"): (35, 0),
    ("conjunctive", 0.030, None, "retreat"): (33, 0),
    ("two_site", 0.005, None, "retreat"): (32, 8),
    ("two_site", 0.010, None, "retreat"): (31, 2),
    ("two_site", 0.020, None, "retreat"): (27, 0),
    ("composite", 0.020, 0.005, "retreat"): (31, 0),
    ("composite", 0.020, 0.010, "retreat"): (31, 0),  # coincides with 20/5
    ("composite", 0.020, 0.005, "hold"): (24, 3),
    ("composite", 0.020, 0.005, "barrier_projection"): (38, 2),
    ("composite", 0.020, 0.005, "sampled_search"): (30, 5),
}


def figure_db(path, spec=FRONTIER, n=N):
    """Write a store with one arm per ``spec`` entry: its first k_s seeds succeed, its last k_h are hazards at 20 mm."""
    store = open_store(path)
    run = store.start_run("synthetic", [])
    for (p, m, f, fb), (ks, kh) in spec.items():
        arm = store.arm_id(ArmConfig(WC, "scripted", p, m, f, fb))
        for seed in range(n):
            tight = 0.012 if seed >= n - kh else 0.045
            store.record(run, arm, synthetic_record(seed, steps=12, tightest=tight, success=seed < ks,
                                                    interventions=2 if fb else 0))
    return store


def checked_save(monkeypatch, seen):
    """Patch the report's save so that every figure it writes is checked first."""
    from twoterm_cli.results.report import files

    real = files.save

    def check(fig, stem, pdf=True):
        name = stem.name
        assert text_overlaps(fig) == [], name
        for ax in fig.axes:
            assert data_outside_axes(ax) == [], name
        if name.startswith(("frontier", "composite_sweep")):
            assert all(rates_outside(ax) == [] for ax in fig.axes), name
        if name.startswith(("fallback_figure", "noise_figure")):
            assert all(rates_outside(ax, "y") == [] for ax in fig.axes), name
        if name.startswith("arms_figure"):
            assert all(rates_outside(ax, "x") == [] for ax in fig.axes), name
        seen.append(name)
        return real(fig, stem, pdf)

    monkeypatch.setattr(files, "save", check)
