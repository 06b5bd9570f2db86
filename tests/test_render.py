"""twoterm render: a stored episode re-simulated, checked against the store, written as an MP4 that decodes."""

import sqlite3

import numpy as np
import pytest

imageio = pytest.importorskip("imageio.v3")
pytest.importorskip("imageio_ffmpeg")
pytest.importorskip("PIL")

from typer.testing import CliRunner  # noqa: E402

from twoterm import Settings, experiments, open_store, run_plan  # noqa: E402
from twoterm_cli.cli import app  # noqa: E402

SEED, STEPS, W, H = 7, 12, 64, 48


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    path = tmp_path_factory.mktemp("render") / "r.db"
    s = Settings(workcells=("frontier_bench",), episodes=1, seed_start=SEED, workers=1, backend="lean", max_steps=STEPS)
    run_plan(open_store(str(path)), experiments.frontier(s, "conjunctive", [0.020]))
    return path


def _render(db, *args):
    return CliRunner().invoke(app, ["render", "--db", str(db), "--seed", str(SEED), "--width", str(W), "--height", str(H),
                                    "--quiet", *args])


def test_side_by_side_mp4_decodes_to_one_frame_per_step(db, tmp_path):
    out, strip = tmp_path / "ep.mp4", tmp_path / "ep.png"
    r = _render(db, "--arm", "2", "--side-by-side", "1", "--out", str(out), "--strip", str(strip))
    assert r.exit_code == 0, r.output
    frames = list(imageio.imiter(out))
    # One frame per control step plus the final state; two arms and a 4-pixel gap side by side.
    assert len(frames) == STEPS + 1
    assert frames[0].shape == (H, 2 * W + 4, 3)
    # The frames show a scene, not a blank buffer: the arm moves between first and last.
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 1.0
    png = imageio.imread(strip)
    # Side by side, the strip holds one row (both arms) per key frame, at 3/4 scale.
    rows = (png.shape[0] + 4) // (int(H * 0.75) + 4)
    assert png.ndim == 3 and png.shape[1] == int((2 * W + 4) * 0.75) and 2 <= rows <= 5


def test_a_changed_stored_episode_is_refused(db, tmp_path):
    # Move the stored payload by 5 mm at step 6: the video would no longer show the stored episode.
    with sqlite3.connect(db) as con:
        ep = con.execute("SELECT id FROM episodes WHERE arm_id = 1 AND seed = ?", (SEED,)).fetchone()[0]
        con.execute("UPDATE steps SET payload_x_m = payload_x_m + 0.005 WHERE episode_id = ? AND t = 6", (ep,))
    try:
        out = tmp_path / "bad.mp4"
        r = _render(db, "--arm", "1", "--out", str(out))
        assert r.exit_code == 2
        assert "payload position differs by 5 mm at step 6" in r.output and not out.exists()
    finally:
        with sqlite3.connect(db) as con:
            con.execute("UPDATE steps SET payload_x_m = payload_x_m - 0.005 WHERE episode_id = ? AND t = 6", (ep,))


@pytest.mark.parametrize("args, message", [
    (["--arm", "99", "--out", "x.mp4"], "no arm '99'"),
    (["--arm", "abc", "--out", "x.mp4"], "at least 6 characters"),
    (["--arm", "1", "--out", "x.avi"], "--out must name an .mp4"),
])
def test_bad_input_is_one_line_and_exit_2(db, tmp_path, args, message):
    r = _render(db, *args)
    assert r.exit_code == 2 and message in r.output, r.output


def test_a_seed_not_stored_is_refused(db):
    r = CliRunner().invoke(app, ["render", "--db", str(db), "--arm", "1", "--seed", "8", "--out", "x.mp4"])
    assert r.exit_code == 2 and "no episode at seed 8" in r.output, r.output
