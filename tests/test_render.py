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
    # Side by side, the strip holds one row (both arms) per key frame, at full size (the overlay is sized for it).
    rows = (png.shape[0] + 4) // (H + 4)
    assert png.ndim == 3 and png.shape[1] == 2 * W + 4 and 2 <= rows <= 5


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


def test_gallery_of_hazard_episodes(db, tmp_path):
    # 12 steps come nowhere near the pair, so a 1000 mm allowance makes every episode a hazard: the gallery holds it.
    out = tmp_path / "gallery"
    r = CliRunner().invoke(app, ["render", "--db", str(db), "--arm", "1", "--where", "hazard", "--limit", "1",
                                 "--allowance", "1000", "--camera", "close", "--width", str(W), "--height", str(H),
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert f"wrote {out / 'index.html'} (1 of 1 episodes, {STEPS + 1} frames)" in r.output
    page = (out / "index.html").read_text()
    mp4, png = out / f"arm1_seed{SEED}.mp4", out / f"arm1_seed{SEED}.png"
    assert f'src="{mp4.name}"' in page and f'src="{png.name}"' in page and "seed 7" in page and "camera close" in page
    assert "hazard at 1000 mm" in page and "http" not in page  # the page refers to no other host
    assert len(list(imageio.imiter(mp4))) == STEPS + 1 and imageio.imread(png).shape[0] == H
    # The library reports progress before each episode and at the end (the CLI's progress bar draws it).
    from twoterm_cli.results.video.gallery import render_gallery

    calls = []
    res = render_gallery(open_store(str(db), readonly=True), "2", "hazard", tmp_path / "g3", limit=1, allowance_m=1.0,
                         camera="top", width=W, height=H, progress=lambda *a: calls.append(a))
    assert calls == [(0, 1, SEED), (1, 1, -1)] and res.matching == 1 and res.entries[0].pick.seed == SEED
    # At 20 mm there is no hazard episode, and discordance needs another arm: each says so in one line.
    for args, message in ((["--where", "hazard"], "has no hazard episodes at 20 mm"),
                          (["--where", "discordant:2"], "no seeds where arms 1 and 2 differ on hazard"),
                          (["--where", "discordant:1"], "names the arm itself"),
                          (["--where", "worst"], "--where must be one of hazard, discordant:ARM2"),
                          (["--where", "hazard", "--seed", "7"], "takes no --seed"),
                          (["--seed", "7", "--camera", "fisheye"], "--camera must be one of")):
        r = CliRunner().invoke(app, ["render", "--db", str(db), "--arm", "1", "--out", str(tmp_path / "g2"), *args])
        assert r.exit_code == 2 and message in r.output, (args, r.output)


def test_discordant_question_picks_the_seeds_whose_outcome_differs(tmp_path):
    from _synthetic import synthetic_record
    from twoterm_cli.arms import ArmConfig
    from twoterm_cli.results.video.gallery import Where, pick_episodes

    store = open_store(str(tmp_path / "s.db"))
    run = store.start_run("synthetic", [])
    a = store.arm_id(ArmConfig("frontier_bench", "scripted"))
    b = store.arm_id(ArmConfig("frontier_bench", "scripted", "conjunctive", 0.02, None, "retreat"))
    for seed, (ta, tb, sa, sb) in enumerate([(0.005, 0.030, True, True), (0.030, 0.030, True, False),
                                             (0.004, 0.006, False, False), (0.050, 0.010, True, True)]):
        store.record(run, a, synthetic_record(seed, steps=10, tightest=ta, success=sa))
        store.record(run, b, synthetic_record(seed, steps=10, tightest=tb, success=sb))
    store.record(run, a, synthetic_record(9, steps=10, tightest=0.001))  # not run on b: never a pair
    (_, _), other, picks = pick_episodes(store, str(a), Where.parse(f"discordant:{b}"), 0.020)
    assert other[0] == b and [p.seed for p in picks] == [0, 3]
    assert [(p.hazard, p.other.hazard) for p in picks] == [(True, False), (False, True)]
    _, _, picks = pick_episodes(store, str(a), Where.parse(f"discordant-success:{b}"), 0.020)
    assert [p.seed for p in picks] == [1]
    _, _, picks = pick_episodes(store, str(a), Where.parse("hazard"), 0.020)
    assert [p.seed for p in picks] == [9, 2, 0]  # tightest first


def test_overlay_text_is_legible_at_the_output_size():
    from PIL import Image, ImageDraw

    from twoterm_cli.results.video.compose import MIN_TEXT_PX, _font, annotate, text_size, wrap

    title = "arm 12: composite, 20 mm, floor 5 mm, barrier_projection  seed 123"
    lines = ["step 299  module 2  terminals -12.3 / 145.6 mm", "slack -12.3 mm", "INTERVENED: barrier_projection"]
    probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    for w, h in ((320, 240), (400, 300), (640, 480)):
        size = text_size(w, h, [title, *lines])
        assert size >= MIN_TEXT_PX  # never the 9 px of before at these sizes
        for text in [title, *lines]:
            pieces = wrap(text, size, w)
            assert " ".join(pieces).split() == text.split()  # nothing lost
            assert all(probe.textlength(p, font=_font(size)) <= w - 10 for p in pieces)  # every line fits the frame
        frame = annotate(np.full((h, w, 3), 255, np.uint8), title, lines, True, True, size)
        # The black text bands take at most a third of the frame's rows: the scene stays visible.
        band_rows = ((frame == 0).all(axis=2).mean(axis=1) > 0.5).sum()
        assert 0 < band_rows < h / 3, band_rows


def test_close_camera_makes_the_busbars_wide():
    import mujoco

    from twoterm_cli.workcells.camera import WorkcellCamera, camera_view
    from twoterm_cli.workcells.env import Workcell
    from twoterm_cli.workcells.spec import load

    wc = Workcell(load("frontier_bench"), camera=False, backend="lean")
    try:
        wc.reset(SEED, np.random.default_rng(SEED))
        widths = {}
        for name in ("overview", "close"):
            cam = WorkcellCamera(wc, 320, 240, camera_view(name))
            try:
                cam._aim()
                cam._renderer.enable_segmentation_rendering()
                cam._renderer.update_scene(wc.sim.data._data, camera=cam.camera)
                seg = cam._renderer.render()
            finally:
                cam.close()
            geom = seg[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
            # Per busbar: its widest run of pixels across a row of the frame, and its pixels in all.
            masks = [(seg[:, :, 0] == g) & geom for g in np.ravel(wc.env.terminal_geoms)]
            widths[name] = [(int(m.sum(axis=1).max()), int(m.sum())) for m in masks]
        assert all(w >= 12 for w, _ in widths["close"]), widths  # the 8 mm busbars: 12 or more pixels wide
        assert all(c >= 3 * o for (_, c), (_, o) in zip(widths["close"], widths["overview"])), widths
    finally:
        wc.close()


def test_agentview_and_top_cameras_are_the_views_they_name():
    import mujoco

    from twoterm_cli.workcells.camera import WorkcellCamera, camera_view
    from twoterm_cli.workcells.env import Workcell
    from twoterm_cli.workcells.spec import load

    wc = Workcell(load("frontier_bench"), camera=False, backend="lean")
    try:
        wc.reset(SEED, np.random.default_rng(SEED))
        m, d = wc.sim.model._model, wc.sim.data._data
        # agentview: the model's own fixed camera, the frame equal to MuJoCo rendering that camera by name.
        cam = WorkcellCamera(wc, W, H, camera_view("agentview"))
        try:
            got = cam.frame()
            assert cam.camera.type == mujoco.mjtCamera.mjCAMERA_FIXED
            assert cam.camera.fixedcamid == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "agentview")
            ref = mujoco.Renderer(m, H, W)
            try:
                ref.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False  # as the camera renders
                ref.update_scene(d, camera="agentview")
                np.testing.assert_array_equal(got, ref.render())
            finally:
                ref.close()
        finally:
            cam.close()
        # top: straight down on the modules' centroid at bench height, from above.
        cam = WorkcellCamera(wc, W, H, camera_view("top"))
        try:
            frame = cam.frame()
            centre = np.mean([d.xpos[b] for b in wc.env.module_bodies], axis=0)
            assert cam.camera.elevation < -89 and cam.camera.lookat[:2] == pytest.approx(centre[:2])
            assert cam.camera.lookat[2] == pytest.approx(wc.env.table_offset[2])
            assert not np.array_equal(frame, got) and frame.std() > 1.0  # another view, and a real image
        finally:
            cam.close()
    finally:
        wc.close()
