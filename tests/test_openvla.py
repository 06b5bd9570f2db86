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
    OpenVLAPolicy, check_openvla, postprocess_action, preprocess_image, prompt_for,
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
    # leaves the upright frame mirrored left-right: red ends up top-right.
    assert tuple(img[20, 200]) == (255, 0, 0) and tuple(img[20, 20]) == (0, 255, 0)
    assert tuple(img[200, 200]) == (0, 0, 255)
    ref = np.asarray(Image.fromarray(np.ascontiguousarray(up[:, ::-1])).resize((224, 224), Image.Resampling.LANCZOS))
    np.testing.assert_array_equal(img, ref)
    crop = np.asarray(preprocess_image(up, center_crop=True))
    assert crop.shape == (224, 224, 3)
    side = np.sqrt(0.9) * 224
    off = (224 - side) / 2
    ref_c = np.asarray(Image.fromarray(ref).resize((224, 224), Image.Resampling.BILINEAR, box=(off, off, off + side, off + side)))
    np.testing.assert_array_equal(crop, ref_c)
    assert not np.array_equal(crop, img)
    with pytest.raises(ValueError):
        preprocess_image(np.zeros((10, 10), dtype=np.uint8))


def test_prompt_and_gripper_postprocessing():
    assert prompt_for("Pick up the Milk Carton") == "In: What action should the robot take to pick up the milk carton?\nOut:"
    a = postprocess_action(RAW_ACTION)
    assert a[-1] == -1.0  # 0.8 (open-ish) -> +1 -> inverted to -1 (robosuite: open)
    assert postprocess_action(np.array([0, 0, 0, 0, 0, 0, 0.2]))[-1] == 1.0
    assert a[1] == -1.0 and a[0] == pytest.approx(0.5)  # translation clipped to the controller range


def test_short_episode_through_the_real_adapter():
    from twoterm_cli.episodes import run_episode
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
