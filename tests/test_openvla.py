"""The OpenVLA adapter with a small stand-in model: preprocessing, prompt, unnorm key, gripper, settle steps, refusals."""

import builtins
import json

import numpy as np
import pytest
from typer.testing import CliRunner

torch = pytest.importorskip("torch", reason="torch is not installed (the openvla extra); .ci/run installs the CPU build")
transformers = pytest.importorskip("transformers", reason="transformers is not installed (the openvla extra)")

from PIL import Image  # noqa: E402

from twoterm_cli.cli import app  # noqa: E402
from twoterm_cli.policies.base import PolicyError  # noqa: E402
from twoterm_cli.policies.openvla import (  # noqa: E402
    OpenVLAPolicy, center_crop_resize, check_openvla, jpeg_round_trip, postprocess_action, preprocess_image, prompt_for,
)

RAW_ACTION = np.array([0.5, -2.0, 0.1, 0.0, 0.02, -0.03, 0.8], dtype=np.float32)


class StandInProcessor:
    """Records the prompt; returns the image as pixel_values the way a processor hands tensors on."""

    def __init__(self):
        self.prompts, self.images = [], []

    def __call__(self, text, image):
        self.prompts.append(text)
        self.images.append(np.asarray(image).copy())
        ids = torch.tensor([[ord(c) % 256 for c in text]])
        pix = torch.from_numpy(np.asarray(image, dtype=np.float32)).permute(2, 0, 1)[None] / 255.0
        return transformers.BatchFeature({"input_ids": ids, "pixel_values": pix})


class StandInVLA(torch.nn.Module):
    """Exposes OpenVLA's predict_action signature and records what it was given."""

    def __init__(self):
        super().__init__()
        self.lin = torch.nn.Linear(3, 7)
        self.calls = []

    def predict_action(self, input_ids=None, pixel_values=None, unnorm_key=None, do_sample=True, **kw):
        self.calls.append({"unnorm_key": unnorm_key, "do_sample": do_sample, "shape": tuple(pixel_values.shape), "dtype": pixel_values.dtype})
        return RAW_ACTION.copy()


def _quadrants(h=256, w=256):
    img = np.zeros((h, w, 3), dtype=np.uint8)
    img[: h // 2, : w // 2] = (255, 0, 0)  # top-left red
    img[: h // 2, w // 2:] = (0, 255, 0)  # top-right green
    img[h // 2:, : w // 2] = (0, 0, 255)  # bottom-left blue
    img[h // 2:, w // 2:] = (255, 255, 255)
    return img


def test_image_rotation_resize_and_crop():
    up = _quadrants()
    img = np.asarray(preprocess_image(up))
    assert img.shape == (224, 224, 3)
    # Raw robosuite frames are bottom-up; rotating the raw frame by 180 degrees
    # leaves the upright frame mirrored left-right: red ends up top-right
    # (within a few levels: the JPEG round trip).
    near = lambda px, rgb: np.abs(px.astype(int) - rgb).max() <= 4  # noqa: E731
    assert near(img[20, 200], (255, 0, 0)) and near(img[20, 20], (0, 255, 0))
    assert near(img[200, 200], (0, 0, 255)) and near(img[200, 20], (255, 255, 255))
    ref = np.asarray(Image.fromarray(jpeg_round_trip(np.ascontiguousarray(up[:, ::-1]))).resize((224, 224), Image.Resampling.LANCZOS))
    np.testing.assert_array_equal(img, ref)
    crop = np.asarray(preprocess_image(up, center_crop=True))
    assert crop.shape == (224, 224, 3)
    np.testing.assert_array_equal(crop, center_crop_resize(ref))
    assert not np.array_equal(crop, img)
    with pytest.raises(ValueError):
        preprocess_image(np.zeros((10, 10), dtype=np.uint8))


def test_jpeg_round_trip_is_lossy_and_close():
    rng = np.random.default_rng(0)
    smooth = np.repeat(np.repeat(rng.integers(0, 256, (16, 16, 3), dtype=np.uint8), 16, 0), 16, 1)
    out = jpeg_round_trip(smooth)
    assert out.shape == smooth.shape and out.dtype == np.uint8
    assert not np.array_equal(out, smooth) and np.abs(out.astype(int) - smooth).mean() < 8.0


def test_center_crop_is_tensorflow_s_crop_and_resize():
    """The box, the corner-aligned bilinear sampling and the uint8 conversion of openvla's crop_and_resize."""
    # A horizontal ramp 0..223: TF samples x = lo (W - 1) + j (hi - lo)(W - 1)/(W - 1) in float32,
    # interpolates linearly (exact on a ramp), and converts v/255 * 255.5 truncated.
    ramp = np.tile(np.arange(224, dtype=np.uint8)[None, :, None], (224, 1, 3))
    out = center_crop_resize(ramp)
    side = np.float32(np.sqrt(np.float32(0.9)))
    lo = (np.float32(1) - side) / np.float32(2)
    x = lo * np.float32(223) + np.arange(224, dtype=np.float32) * (side * np.float32(223) / np.float32(223))
    expect = np.clip((x / np.float32(255)) * np.float32(255.5), 0, 255).astype(np.uint8)
    assert np.abs(out[100, :, 0].astype(int) - expect).max() <= 1  # float32 rounding of the lerp at most
    assert out[0, 0, 0] == 5 and out[0, -1, 0] == 217  # the crop keeps sqrt(0.9) of each side: 5.7 .. 217.3
    flat = np.full((224, 224, 3), 77, dtype=np.uint8)
    np.testing.assert_array_equal(center_crop_resize(flat), flat)  # 77/255*255.5 = 77.15, truncated


def test_prompt_and_gripper_postprocessing():
    assert prompt_for("Pick up the Milk Carton") == "In: What action should the robot take to pick up the milk carton?\nOut:"
    a = postprocess_action(RAW_ACTION)
    assert a[-1] == -1.0  # 0.8 (open-ish) -> +1 -> inverted to -1 (robosuite: open)
    assert postprocess_action(np.array([0, 0, 0, 0, 0, 0, 0.2]))[-1] == 1.0
    assert a[1] == -1.0 and a[0] == pytest.approx(0.5)  # translation clipped to the controller range


def test_short_episode_through_the_real_adapter():
    from twoterm_cli.rollout.episodes import run_episode
    from twoterm_cli.workcells.env import Workcell
    from twoterm_cli.workcells.spec import load

    model, proc = StandInVLA(), StandInProcessor()
    policy = OpenVLAPolicy(model, proc, unnorm_key="libero_object", center_crop=False, device="cpu", dtype=torch.float32)
    wc = Workcell(load("frontier_bench"), camera=True)
    rec = run_episode(wc, policy, seed=3, max_steps=3).record
    assert rec.steps == 3 and wc.t == 10 + 3  # ten no-op settle steps, then the policy
    assert len(model.calls) == 3
    assert all(c["unnorm_key"] == "libero_object" and c["do_sample"] is False for c in model.calls)
    assert model.calls[0]["shape"] == (1, 3, 224, 224)
    assert proc.prompts[0] == prompt_for(load("frontier_bench").instruction)
    np.testing.assert_allclose(rec.cmd[0], [0.5, -1.0, 0.1])
    assert proc.images[0].shape == (224, 224, 3) and proc.images[0].std() > 1.0  # a real rendered frame
    wc.close()


def test_loader_refusals(tmp_path):
    with pytest.raises(PolicyError, match="not found"):
        check_openvla(str(tmp_path / "missing"), trust_remote_code=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(PolicyError, match="not a model folder"):
        check_openvla(str(empty), trust_remote_code=True)
    (empty / "config.json").write_text(json.dumps({"model_type": "openvla"}))
    with pytest.raises(PolicyError, match="no weights"):
        check_openvla(str(empty), trust_remote_code=True)
    (empty / "model.safetensors").write_bytes(b"")
    with pytest.raises(PolicyError, match="--trust-remote-code"):
        check_openvla(str(empty))
    assert check_openvla(str(empty), trust_remote_code=True) == empty
    # An explicit unnorm key the checkpoint has no statistics for is refused before loading it.
    (empty / "dataset_statistics.json").write_text(json.dumps({"libero_object": {"action": {}}}))
    assert check_openvla(str(empty), trust_remote_code=True, unnorm_key="libero_object") == empty
    with pytest.raises(PolicyError, match="no action statistics for unnorm key 'libero_spatial'.*libero_object"):
        check_openvla(str(empty), trust_remote_code=True, unnorm_key="libero_spatial")


def test_missing_extra(monkeypatch, tmp_path):
    real = builtins.__import__

    def fake(name, *a, **k):
        if name in ("torch", "transformers"):
            raise ImportError(f"No module named {name!r}", name=name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(PolicyError, match="openvla"):
        check_openvla(str(tmp_path), trust_remote_code=True)


def test_cli_refuses_before_any_episode(tmp_path):
    db = tmp_path / "o.db"
    r = CliRunner().invoke(app, ["frontier", "--policy", f"openvla:{tmp_path / 'nope'}", "--episodes", "1", "--db", str(db)])
    assert r.exit_code == 2 and "not found" in r.output and not db.exists()
    model = tmp_path / "ckpt"
    model.mkdir()
    (model / "config.json").write_text("{}")
    (model / "model.safetensors").write_bytes(b"")
    r = CliRunner().invoke(app, ["reach", "--policy", f"openvla:{model}", "--episodes", "1", "--db", str(db)])
    assert r.exit_code == 2 and "--trust-remote-code" in r.output and not db.exists()


def test_bind_takes_the_libero_suites_defaults():
    from types import SimpleNamespace

    from twoterm_cli.policies.openvla import TASK_MAX_STEPS

    lib = lambda suite: SimpleNamespace(libero=SimpleNamespace(suite=suite))  # noqa: E731
    model = StandInVLA()
    p = OpenVLAPolicy(model, StandInProcessor(), device="cpu", dtype=torch.float32)
    p.bind(lib("libero_spatial"))
    assert p.unnorm_key == "libero_spatial" and p.step_budget == TASK_MAX_STEPS["libero_spatial"] == 220
    p.bind(SimpleNamespace(libero=None))  # a home-built workcell: the options as given
    assert p.unnorm_key is None and p.step_budget is None
    # openvla's check: a checkpoint trained on the no-noops dataset carries only that key.
    model.norm_stats = {"libero_object_no_noops": {}}
    p.bind(lib("libero_object"))
    assert p.unnorm_key == "libero_object_no_noops" and p.step_budget == 280
    with pytest.raises(PolicyError, match="libero_goal"):
        p.bind(lib("libero_goal"))
    explicit = OpenVLAPolicy(model, StandInProcessor(), unnorm_key="libero_object_no_noops")
    explicit.bind(lib("libero_10"))
    assert explicit.unnorm_key == "libero_object_no_noops" and explicit.step_budget == 520


def _openvla_pipeline(raw: np.ndarray) -> np.ndarray:
    """openvla's get_libero_image + resize_image on LIBERO's raw frame, written out again: rotate, JPEG, Lanczos 224."""
    import io

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(raw[::-1, ::-1])).save(buf, format="JPEG", quality=95, subsampling="4:2:0")
    return np.asarray(Image.open(buf).convert("RGB").resize((224, 224), Image.Resampling.LANCZOS))


@pytest.mark.slow
def test_libero_episode_feeds_libero_s_own_observation_rotated_and_resized():
    """End to end in a LIBERO workcell: settle steps, the suite's unnorm key, the task language, and the image."""
    pytest.importorskip("libero", reason="LIBERO is not installed (the libero extra)")
    from twoterm_cli.rollout.episodes import run_episode
    from twoterm_cli.workcells.env import Workcell
    from twoterm_cli.workcells.libero_scene import resolve_task
    from twoterm_cli.workcells.spec import load

    spec = load("libero_frontier_bench")
    model, proc = StandInVLA(), StandInProcessor()
    policy = OpenVLAPolicy(model, proc, device="cpu", dtype=torch.float32)
    wc = Workcell(spec, camera=True)
    # What LIBERO's own env.step returns (the dict openvla's evaluation reads), and the last one
    # before each action is asked for: the frame openvla would be given at that step.
    returned, own = [], []
    step, act = wc.env.step, policy.act

    def recording_step(action):
        out = step(action)
        returned.append(np.array(out[0]["agentview_image"]))
        return out

    def recording_act(obs):
        own.append(returned[-1])
        return act(obs)

    wc.env.step = recording_step
    policy.act = recording_act
    try:
        rec = run_episode(wc, policy, seed=2, max_steps=2).record
    finally:
        wc.close()
    assert rec.steps == 2 and wc.t == 10 + 2 and len(returned) == 12  # ten no-op settle steps, then the policy
    assert spec.libero.suite == "libero_object"
    assert policy.unnorm_key == "libero_object" and policy.step_budget == 280
    assert all(c["unnorm_key"] == "libero_object" and c["do_sample"] is False for c in model.calls)
    language = resolve_task("libero_object", spec.libero.task).language  # LIBERO's: the task name, spaced
    assert language == spec.libero.task.replace("_", " ") and language.startswith("pick up the")
    assert proc.prompts[0] == prompt_for(language) == f"In: What action should the robot take to {language}?\nOut:"
    assert own[0].shape == (256, 256, 3) and own[0].std() > 5.0  # LIBERO's agentview at 256 px, a real frame
    assert proc.images[0].shape == (224, 224, 3) and model.calls[0]["shape"] == (1, 3, 224, 224)
    for raw, given in zip(own, proc.images):
        np.testing.assert_array_equal(given, _openvla_pipeline(raw))
        # Orientation: the rotated frame, not the raw one, nor either flip alone.
        for wrong in (raw, raw[::-1], raw[:, ::-1]):
            assert np.abs(given.astype(int) - _openvla_pipeline(np.ascontiguousarray(wrong[::-1, ::-1]))).mean() > 3.0
