"""The OpenVLA adapter: a frozen OpenVLA checkpoint on disk as a twoterm policy.

Needs the ``openvla`` extra (torch, transformers) and a GPU to run at a useful
speed. The core never imports torch; this module imports it only when a
policy is loaded. Preprocessing and postprocessing follow openvla/openvla's
LIBERO evaluation (experiments/robot): the simulator frame rotated 180
degrees, resized to 224 x 224 (Lanczos, antialiased), optionally centre
cropped to 0.9 of its area and resized back for checkpoints finetuned with
image augmentation; the prompt ``In: What action should the robot take to
{instruction}?\\nOut:``; ``predict_action(..., unnorm_key=..., do_sample=False)``;
the gripper normalised to [-1, 1], binarised, then inverted; 10 no-op steps
at the start of each episode.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from .base import PolicyError

IMAGE_SIZE = 224
CROP_AREA = 0.9
SETTLE_STEPS = 10
_MODEL_FILES = ("config.json",)
_WEIGHT_SUFFIXES = (".safetensors", ".bin")


def prompt_for(instruction: str) -> str:
    """Return OpenVLA's prompt for a task instruction."""
    return f"In: What action should the robot take to {instruction.lower()}?\nOut:"


def preprocess_image(frame: np.ndarray, center_crop: bool = False):
    """Return the 224 x 224 RGB PIL image OpenVLA expects from an upright (H, W, 3) uint8 frame.

    The upright frame is robosuite's raw (OpenGL, bottom-up) frame flipped
    vertically; OpenVLA's LIBERO training data rotated the raw frame by 180
    degrees, so the same rotation is applied to the raw frame here.
    """
    from PIL import Image

    arr = np.asarray(frame)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8, got {arr.shape} {arr.dtype}")
    raw = arr[::-1]
    rotated = np.ascontiguousarray(raw[::-1, ::-1])
    img = Image.fromarray(rotated).resize((IMAGE_SIZE, IMAGE_SIZE), Image.Resampling.LANCZOS)
    if center_crop:
        side = math.sqrt(CROP_AREA) * IMAGE_SIZE
        off = (IMAGE_SIZE - side) / 2
        img = img.resize((IMAGE_SIZE, IMAGE_SIZE), Image.Resampling.BILINEAR, box=(off, off, off + side, off + side))
    return img


def postprocess_action(action: np.ndarray) -> np.ndarray:
    """Return the 7-D controller action from OpenVLA's output: gripper to {-1, +1}, then inverted.

    OpenVLA predicts the gripper in [0, 1] with 1 = open; robosuite closes on +1.
    """
    a = np.asarray(action, dtype=float).reshape(-1).copy()
    if a.shape != (7,):
        raise ValueError(f"OpenVLA action must have 7 entries, got {a.shape}")
    a[-1] = np.sign(2.0 * a[-1] - 1.0)
    a[-1] *= -1.0
    a[:6] = np.clip(a[:6], -1.0, 1.0)
    return a


def _import_torch():
    try:
        import torch  # noqa: F401
        import transformers  # noqa: F401
    except ImportError as exc:
        raise PolicyError(
            f"the OpenVLA adapter needs the 'openvla' extra ({exc.name} is not installed): "
            "pip install torch==2.13.0 && pip install 'twoterm[openvla]'"
        ) from None
    return torch, transformers


def check_openvla(path: str, trust_remote_code: bool = False, **_options) -> Path:
    """Return the checkpoint folder if it can be loaded; raise PolicyError saying why not.

    Checked before any episode starts: the extra is installed, the path is a
    folder holding a model (config.json and weights), and remote code is
    allowed (OpenVLA checkpoints carry their model code; loading runs it).
    """
    _import_torch()
    p = Path(path).expanduser()
    if not p.exists():
        raise PolicyError(f"OpenVLA checkpoint not found: {p}")
    if not p.is_dir() or not all((p / f).exists() for f in _MODEL_FILES):
        raise PolicyError(f"{p} is not a model folder (no config.json); point --policy openvla:PATH at a saved checkpoint")
    if not any(f.suffix in _WEIGHT_SUFFIXES for f in p.iterdir()):
        raise PolicyError(f"{p} holds no weights (*.safetensors or *.bin)")
    if not trust_remote_code:
        raise PolicyError(
            "refusing to load an OpenVLA checkpoint without --trust-remote-code: the checkpoint ships its own "
            "model code and loading it runs that code; pass --trust-remote-code if you trust its source"
        )
    return p


class OpenVLAPolicy:
    """A frozen OpenVLA model and its processor, driven through the twoterm Policy protocol."""

    name = "openvla"
    needs_image = True
    settle_steps = SETTLE_STEPS

    def __init__(self, model, processor, unnorm_key: str | None = None, instruction: str | None = None,
                 center_crop: bool = False, device=None, dtype=None):
        self.model = model
        self.processor = processor
        self.unnorm_key = unnorm_key
        self.instruction_override = instruction
        self.center_crop = bool(center_crop)
        self.device = device
        self.dtype = dtype
        self.instruction = ""

    @classmethod
    def load(cls, path: str, unnorm_key: str | None = None, instruction: str | None = None, trust_remote_code: bool = False,
             center_crop: bool = False, device: str | None = None) -> "OpenVLAPolicy":
        """Return the policy loaded from a local checkpoint folder (no download), on CUDA when present."""
        p = check_openvla(path, trust_remote_code=trust_remote_code)
        torch, transformers = _import_torch()
        cuda = torch.cuda.is_available() if device is None else device.startswith("cuda")
        dev = device or ("cuda:0" if cuda else "cpu")
        dtype = torch.bfloat16 if cuda else torch.float32
        if not cuda:
            warnings.warn("OpenVLA-7B on the CPU takes tens of seconds per action; use a GPU for real runs", stacklevel=2)
        auto = getattr(transformers, "AutoModelForVision2Seq", None) or transformers.AutoModelForImageTextToText
        processor = transformers.AutoProcessor.from_pretrained(str(p), trust_remote_code=True, local_files_only=True)
        model = auto.from_pretrained(str(p), torch_dtype=dtype, trust_remote_code=True, local_files_only=True,
                                     low_cpu_mem_usage=True).to(dev)
        model.eval()
        return cls(model, processor, unnorm_key, instruction, center_crop, dev, dtype)

    def reset(self, seed: int, instruction: str) -> None:
        # The model is deterministic (greedy decoding); seeding torch keeps any kernel nondeterminism out.
        torch, _ = _import_torch()
        torch.manual_seed(int(seed))
        self.instruction = self.instruction_override or instruction

    def get_state(self) -> dict:
        return {"instruction": self.instruction}

    def set_state(self, state: dict) -> None:
        self.instruction = state["instruction"]

    def act(self, obs) -> np.ndarray:
        if obs.image is None:
            raise PolicyError("OpenVLA needs camera images; the workcell was built without rendering")
        torch, _ = _import_torch()
        image = preprocess_image(obs.image, self.center_crop)
        inputs = self.processor(prompt_for(self.instruction), image)
        if self.device is not None:
            inputs = inputs.to(self.device, dtype=self.dtype) if hasattr(inputs, "to") else inputs
        with torch.inference_mode():
            action = self.model.predict_action(**inputs, unnorm_key=self.unnorm_key, do_sample=False)
        if hasattr(action, "detach"):
            action = action.detach().float().cpu().numpy()
        return postprocess_action(np.asarray(action))
