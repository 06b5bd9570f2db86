"""An arm's identity: everything that changes an episode makes a new arm; a path alone does not."""

import os
import sqlite3
from dataclasses import replace

import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.running.experiments import Settings, fallback, frontier, noise
from twoterm_cli.policies.base import checkpoint_digest

def _text():
    from twoterm_cli._resources import workcells_dir

    return (workcells_dir() / "frontier_bench.toml").read_text()


@pytest.fixture
def wc(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text(_text().replace('name = "frontier_bench"', 'name = "mine"').replace("max_steps = 300", "max_steps = 30"))
    return p


def _hashes(plan):
    return {a.config_hash for a in plan.arms}


def _frontier(wc, **kw):
    s = Settings(workcells=(str(wc),), episodes=2, workers=1, **{k: v for k, v in kw.items() if k in Settings.__dataclass_fields__})
    extra = {k: v for k, v in kw.items() if k not in Settings.__dataclass_fields__}
    return frontier(s, extra.pop("predicate", "conj"), extra.pop("margins", [0.02]), **extra)


def test_path_is_a_label(wc, monkeypatch):
    monkeypatch.chdir(wc.parent)
    a, b = _frontier(wc), _frontier("mine.toml")
    assert _hashes(a) == _hashes(b)
    assert {x.workcell for x in a.arms} == {"mine"}


@pytest.mark.parametrize("change", ["separation", "height", "max_steps_file", "payload"])
def test_editing_the_workcell_makes_new_arms(wc, change):
    before = _hashes(_frontier(wc))
    text = wc.read_text()
    text = {
        "separation": lambda t: t.replace("separation_mm = 50", "separation_mm = 120"),
        "height": lambda t: t.replace("height_mm = 196", "height_mm = 45"),
        "max_steps_file": lambda t: t.replace("max_steps = 30", "max_steps = 31"),
        "payload": lambda t: t.replace('payload = "carton"', 'payload = "can"'),
    }[change](text)
    wc.write_text(text)
    after = _hashes(_frontier(wc))
    assert before.isdisjoint(after)  # the unfiltered arm too: every arm ran the old geometry


def test_each_setting_makes_new_arms(wc):
    base = _frontier(wc)
    variants = {
        "max_steps": _frontier(wc, max_steps=10),
        "horizon": _frontier(wc, horizon=4),
        "policy": _frontier(wc, policy="scripted_arc"),
        "margin": _frontier(wc, margins=[0.021]),
        "fallback": _frontier(wc, fallback="hold"),
    }
    b = {a.predicate: a.config_hash for a in base.arms}
    for name, plan in variants.items():
        got = {a.predicate: a.config_hash for a in plan.arms}
        assert got["conjunctive"] != b["conjunctive"], name
        if name in ("max_steps", "policy"):
            assert got["none"] != b["none"], name  # the unfiltered episode changes too
    s = Settings(workcells=(str(wc),), episodes=2, workers=1)
    f1 = fallback(s, "composite", 0.02, ["barrier", "search"], 0.005, alpha=0.5)
    f2 = fallback(s, "composite", 0.02, ["barrier", "search"], 0.005, alpha=0.9)
    f3 = fallback(s, "composite", 0.02, ["barrier", "search"], 0.005, alpha=0.5, barrier_iterations=1)
    f4 = fallback(s, "composite", 0.02, ["barrier", "search"], 0.005, alpha=0.5, search_to_boundary=True)
    by = lambda p: {a.fallback: a.config_hash for a in p.arms}  # noqa: E731
    assert by(f1)["barrier_projection"] != by(f2)["barrier_projection"] != by(f3)["barrier_projection"]
    assert by(f1)["sampled_search"] == by(f2)["sampled_search"] != by(f4)["sampled_search"]
    n1 = noise(s, "two-site", 0.01, [0.005], [])
    n2 = noise(s, "two-site", 0.01, [0.010], [])
    assert {a.config_hash for a in n1.arms if a.noise_kind != "none"}.isdisjoint(a.config_hash for a in n2.arms)
    # Every fallback parameter is stored, defaults included.
    bp = next(a for a in f1.arms if a.fallback == "barrier_projection")
    assert {"alpha", "iterations", "eps", "bisections", "target_floor"} <= set(bp.fallback_params)


def test_backend_sim_version_and_gain_are_identity():
    a = ArmConfig("w", "scripted", "conjunctive", 0.02, None, "retreat", workcell_spec={"name": "w"})
    assert replace(a, backend="lean").config_hash != a.config_hash
    assert replace(a, sim_version="999").config_hash != a.config_hash
    assert replace(a, forecast_gain=[[0.01] * 3, [0.01] * 3]).config_hash != a.config_hash
    # A checkpoint is known by its digest: its path is a label.
    x = replace(a, policy="bc:/one/path/model.pt", policy_digest="abc")
    y = replace(a, policy="bc:/another/place/model.pt", policy_digest="abc")
    z = replace(a, policy="bc:/one/path/model.pt", policy_digest="abd")
    assert x.config_hash == y.config_hash != z.config_hash
    # Old rows (no sim_version recorded) never match a current arm.
    old = ArmConfig.from_json('{"workcell": "w", "policy": "scripted"}')
    assert old.sim_version != ArmConfig("w", "scripted").sim_version


def test_checkpoint_digest_is_content(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        (d / "config.json").write_text("{}")
        (d / "model.safetensors").write_bytes(os.urandom(0) + b"x" * (3 << 20))
    assert checkpoint_digest(a) == checkpoint_digest(b)
    with open(b / "model.safetensors", "r+b") as f:
        f.seek((3 << 20) - 10)
        f.write(b"y")  # the last MiB changed
    assert checkpoint_digest(a) != checkpoint_digest(b)


def _cli(*args):
    r = CliRunner().invoke(app, [str(x) for x in args], catch_exceptions=False)
    return r.exit_code, r.output


def test_resume_never_reuses_another_configuration(tmp_path, wc, monkeypatch):
    # The repro: a short --max-steps run must not count as done for a longer run,
    # and an edited workcell must not reuse the old file's episodes.
    db = tmp_path / "m.db"
    code, out = _cli("frontier", "--margins", 20, "-n", 2, "--max-steps", 5, "-j", 1, "--db", db, "-w", wc, "-q")
    assert code == 0, out
    code, out = _cli("frontier", "--margins", 20, "-n", 3, "-j", 1, "--db", db, "-w", wc, "-q")
    assert code == 0 and "6 episodes added" in out, out
    wc.write_text(wc.read_text().replace("separation_mm = 50", "separation_mm = 120").replace("height_mm = 196", "height_mm = 45"))
    # One name is one workcell per database (tables and `report --workcell` go by name): the edited file is refused...
    code, out = _cli("frontier", "--margins", 20, "-n", 3, "-j", 1, "--db", db, "-w", wc, "-q")
    assert code == 2 and "already holds a different workcell named 'mine'" in out, out
    # ... until it says it is another workcell; then it makes new arms and reuses nothing.
    wc.write_text(wc.read_text().replace('name = "mine"', 'name = "mine_v2"'))
    code, out = _cli("frontier", "--margins", 20, "-n", 3, "-j", 1, "--db", db, "-w", wc, "-q")
    assert code == 0 and "6 episodes added" in out, out
    wc.write_text(wc.read_text().replace('name = "mine_v2"', 'name = "mine"').replace("separation_mm = 120", "separation_mm = 50")
                  .replace("height_mm = 45", "height_mm = 196"))
    c = sqlite3.connect(db)
    assert c.execute("SELECT COUNT(DISTINCT workcell_digest) FROM arms").fetchone()[0] == 2
    assert sorted(r[0] for r in c.execute("SELECT DISTINCT max_steps FROM arms")) == [5, 30]
    # The same file by a relative path: nothing new.
    monkeypatch.chdir(wc.parent)
    code, out = _cli("frontier", "--margins", 20, "-n", 3, "-j", 1, "--db", db, "-w", "mine.toml", "-q")
    assert code == 0 and "0 episodes added" in out, out


def test_the_digest_is_sha256_of_the_canonical_json():
    # arms.digest uses CPython's built-in SHA-256 (no OpenSSL on the light commands' path): it must be hashlib's.
    import hashlib

    from twoterm_cli.arms import canonical_json, digest

    for data in ({}, {"b": [1, 2.5, None], "a": "µ"}, list(range(1000)), "x" * 100_000):
        assert digest(data) == hashlib.sha256(canonical_json(data).encode()).hexdigest()
        assert digest(data, 16) == digest(data)[:16]
