"""The behaviour-cloning policy: checkpoints round-trip and are validated, training is deterministic,
the observation holds no module geometry, and `--policy bc` runs episodes from the command line."""

import copy
import json
import zipfile

import numpy as np
import pytest
from typer.testing import CliRunner

from twoterm_cli.cli import app
from twoterm_cli.policies.base import PolicyError
from twoterm_cli.policies.bc import (FEATURES, content_hash, features, load_checkpoint,
                                     save_checkpoint, shipped_checkpoint)
from twoterm_cli.policies.registry import label, policy_digest, resolve

torch = pytest.importorskip("torch")

from twoterm_cli.running.training import TrainConfig, clean_action, train_policy  # noqa: E402

TINY = dict(workcell="frontier_bench", demos=2, epochs=3, hidden=(16, 16), batch=64, chunk=3)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny checkpoint trained from two demos (and the result of training it)."""
    out = tmp_path_factory.mktemp("bc") / "tiny.npz"
    return train_policy(out, TrainConfig(**TINY))


def _arrays(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def test_training_is_byte_identical(tiny, tmp_path):
    again = train_policy(tmp_path / "again.npz", TrainConfig(**TINY))
    assert again.path.read_bytes() == tiny.path.read_bytes()
    assert again.digest == tiny.digest
    other = train_policy(tmp_path / "other.npz", TrainConfig(**{**TINY, "seed": 1}))
    assert other.digest != tiny.digest  # the training seed reaches the weights
    assert tiny.plot.exists() and tiny.plot.stat().st_size > 0


def test_checkpoint_round_trip(tiny, tmp_path):
    c = load_checkpoint(tiny.path)
    assert c.digest == tiny.digest == policy_digest(f"bc:{tiny.path}")
    assert c.meta["demos_run"] == 2 and c.meta["demos_kept"] == len(c.demo_seeds) == tiny.demos_kept
    assert c.meta["train"]["seed"] == 0 and c.meta["hidden"] == [16, 16] and c.meta["workcell"] == "frontier_bench"
    # Saving the loaded arrays again gives the same bytes, and the numpy forward pass matches torch's.
    arrays = {k: v for k, v in c.arrays.items() if k != "content_hash"}
    save_checkpoint(tmp_path / "copy.npz", arrays)
    assert (tmp_path / "copy.npz").read_bytes() == tiny.path.read_bytes()
    net = torch.nn.Sequential(torch.nn.Linear(len(FEATURES), 16), torch.nn.ReLU(), torch.nn.Linear(16, 16),
                              torch.nn.ReLU(), torch.nn.Linear(16, 21)).double()
    with torch.no_grad():
        for i, m in enumerate(net[::2]):
            m.weight.copy_(torch.tensor(c.arrays[f"w{i}"], dtype=torch.float64))
            m.bias.copy_(torch.tensor(c.arrays[f"b{i}"], dtype=torch.float64))
        x = np.random.default_rng(0).normal(size=(5, len(FEATURES)))
        np.testing.assert_allclose(c.net(x), net(torch.tensor(x)).numpy(), rtol=1e-10, atol=1e-12)
    # The same checkpoint at another path is the same policy: one digest, and identity keeps the kind only.
    assert policy_digest(f"bc:{tmp_path / 'copy.npz'}") == c.digest


def _rewrite(src, dst, edit):
    arrays = {k: v for k, v in _arrays(src).items() if k != "content_hash"}
    edit(arrays)
    save_checkpoint(dst, arrays)


def _meta_edit(**changes):
    def edit(a):
        m = json.loads(str(a["meta"]))
        m.update(changes)
        a["meta"] = np.array(json.dumps(m))
    return edit


@pytest.mark.parametrize("case, message", [
    ("missing", "not found"),
    ("not_zip", "not a readable .npz"),
    ("truncated", "not a readable .npz"),
    ("edited", "content hash does not match"),
    ("version", "format version 99"),
    ("features", "other observation features"),
    ("shape", "layer 1 has weight"),
    ("output", "outputs 21 values, expected 7 x chunk 2"),
    ("no_meta", "missing meta"),
])
def test_bad_checkpoints_exit_2(tiny, tmp_path, case, message):
    p = tmp_path / f"{case}.npz"
    if case == "not_zip":
        p.write_text("these are not weights")
    elif case == "truncated":
        p.write_bytes(tiny.path.read_bytes()[:5000])
    elif case == "edited":
        # Change one weight in place, keep the stored hash: the file still opens but is not what was trained.
        a = _arrays(tiny.path)
        a["w0"][0, 0] += 1.0
        with zipfile.ZipFile(p, "w") as z:
            for k, v in a.items():
                with z.open(f"{k}.npy", "w") as f:
                    np.lib.format.write_array(f, v)
    elif case == "version":
        _rewrite(tiny.path, p, _meta_edit(format_version=99))
    elif case == "features":
        _rewrite(tiny.path, p, _meta_edit(features=["eef_x"]))
    elif case == "shape":
        _rewrite(tiny.path, p, lambda a: a.update(w1=np.zeros((16, 15), np.float32)))
    elif case == "output":
        _rewrite(tiny.path, p, _meta_edit(chunk=2))
    elif case == "no_meta":
        _rewrite(tiny.path, p, lambda a: a.pop("meta"))
    with pytest.raises(PolicyError, match=message):
        load_checkpoint(p)
    r = CliRunner().invoke(app, ["reach", "--workcell", "frontier_bench", "--policy", f"bc:{p}", "--episodes", "1",
                                 "--db", str(tmp_path / "x.db"), "--workers", "1"])
    assert r.exit_code == 2, r.output
    assert message.split()[0] in r.output and str(p.name) in r.output
    assert not (tmp_path / "x.db").exists()  # refused before any episode or database


def test_names_labels_and_shipped_checkpoint():
    e, path = resolve("bc")
    assert path == shipped_checkpoint() and e.label == "BC (scripted demos)"
    assert label("bc") == "BC (scripted demos)" and label("bc:/x/mine.npz") == "BC (scripted demos) (mine.npz)"
    c = load_checkpoint(shipped_checkpoint())
    assert c.meta["workcell"] == "frontier_bench" and policy_digest("bc") == c.digest
    assert c.meta["demos_kept"] == len(c.demo_seeds) > 0


def test_observation_excludes_module_geometry():
    # The same seed in two workcells that differ only in where the module stands (and its pair
    # separation) gives the policy the same observation vector: it cannot see the hazard.
    from twoterm_cli.seeds import LAYOUT_STREAM, episode_rng
    from twoterm_cli.workcells.env import Workcell
    from twoterm_cli.workcells.spec import WorkcellSpec, load

    base = load("frontier_bench")
    data = copy.deepcopy(base.to_data())
    mod = data["modules"][0] if "modules" in data else data["module"][0]
    key = "center_m" if "center_m" in mod else "center_mm"
    mod[key] = [mod[key][0] + (0.06 if key == "center_m" else 60), mod[key][1] + (0.03 if key == "center_m" else 30)]
    moved = WorkcellSpec.from_data(data)
    assert moved.digest != base.digest
    vecs = []
    for spec in (base, moved):
        wc = Workcell(spec, backend="lean")
        try:
            obs = wc.reset(3, episode_rng(3, LAYOUT_STREAM))
            vecs.append(features(obs))
            assert not np.allclose(wc.geometry.true_terminal_clearances(), 0)
        finally:
            wc.close()
    np.testing.assert_array_equal(vecs[0], vecs[1])
    assert vecs[0].shape == (len(FEATURES),)


def test_demo_labels_are_the_scripted_command_without_its_noise():
    from twoterm_cli.policies.scripted import ScriptedPickPlace
    from twoterm_cli.workcells.env import Observation

    obs = Observation(eef_pos=np.array([0.0, -0.1, 1.0]), eef_quat=np.array([0, 0, 0, 1.0]), gripper_qpos=np.zeros(2),
                      payload_pos=np.array([0.02, -0.2, 0.85]), payload_quat=np.array([0, 0, 0, 1.0]),
                      payload_half_height=0.05, place_pos=np.array([0.0, 0.2, 0.8]), bench_z=0.8, t=0)
    p = ScriptedPickPlace()
    p.reset(5, "")
    quiet = ScriptedPickPlace()
    quiet.set_state(p.get_state())
    quiet.params.noise = 0.0
    action, lab = clean_action(p, obs)
    np.testing.assert_allclose(lab, quiet.act(obs), atol=1e-12)
    assert np.abs(action[:3] - lab[:3]).max() > 0  # the executed command carried the noise


def test_policy_bc_runs_an_episode_from_the_cli(tmp_path):
    db = tmp_path / "bc.db"
    r = CliRunner().invoke(app, ["reach", "--workcell", "frontier_bench", "--policy", "bc", "--episodes", "1",
                                 "--max-steps", "40", "--workers", "1", "--db", str(db)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["sql", "--db", str(db), "SELECT policy, policy_digest FROM arms"])
    assert r.exit_code == 0, r.output
    assert load_checkpoint(shipped_checkpoint()).digest[:12] in r.output
    # The policy moves the arm toward the payload: it commands translation, and the steps were simulated.
    r = CliRunner().invoke(app, ["sql", "--db", str(db), "--format", "json",
                                 "SELECT count(*) AS n, max(abs(cmd_dx) + abs(cmd_dy) + abs(cmd_dz)) AS u FROM steps"])
    assert r.exit_code == 0, r.output
    row = json.loads(r.output)[0]
    assert row["n"] == 40 and row["u"] > 0.1


def test_policy_show(tiny):
    r = CliRunner().invoke(app, ["policy", "show", str(tiny.path), "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.output)
    assert info["content_hash"] == tiny.digest and info["demos_run"] == 2 and info["training_seed"] == 0
    r = CliRunner().invoke(app, ["policy", "show", str(tiny.path.parent / "nope.npz")])
    assert r.exit_code == 2 and "not found" in r.output


def test_content_hash_covers_every_array():
    a = {"x": np.zeros(3), "meta": np.array("{}")}
    h = content_hash(a)
    assert content_hash({**a, "x": np.zeros(3, np.float32)}) != h  # dtype
    assert content_hash({**a, "x": np.zeros((1, 3))}) != h  # shape
    assert content_hash({**a, "y": np.zeros(0)}) != h  # a new array
