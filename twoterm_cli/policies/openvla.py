"""The OpenVLA adapter: a frozen OpenVLA checkpoint on disk as a twoterm policy.

Needs the ``openvla`` extra (torch, transformers) and a GPU to run at a useful
speed. The core never imports torch; this module imports it only when a
policy is loaded. Preprocessing and postprocessing follow openvla/openvla's
LIBERO evaluation (``experiments/robot/libero/run_libero_eval.py`` and its
``libero_utils``, ``openvla_utils``, ``robot_utils``): the 256 x 256
agentview frame rotated 180 degrees, JPEG-encoded and decoded (as its RLDS
dataset builder stored the training frames), resized to 224 x 224 (Lanczos,
antialiased), and for checkpoints finetuned with image augmentation centre
cropped to 0.9 of its area and resized back (TensorFlow's
``crop_and_resize``, reproduced here in float32); the prompt ``In: What
action should the robot take to {instruction}?\\nOut:``;
``predict_action(..., unnorm_key=..., do_sample=False)`` with the suite's
un-normalisation key (``{suite}_no_noops`` where the checkpoint has that one
instead); the gripper normalised to [-1, 1], binarised, then inverted; 10
no-op steps at the start of each episode. In a LIBERO workcell the suite
gives the defaults: its name is the unnorm key, its task language the
instruction, and :data:`TASK_MAX_STEPS` the step budget openvla's evaluation
gives the suite (:meth:`OpenVLAPolicy.bind`).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from .base import PolicyError

IMAGE_SIZE = 224
CROP_AREA = 0.9
SETTLE_STEPS = 10
#: openvla's run_libero_eval.py step budget per suite (its comments: the longest training demo plus a margin).
TASK_MAX_STEPS = {"libero_spatial": 220, "libero_object": 280, "libero_goal": 300, "libero_10": 520, "libero_90": 400}
#: ``tf.image.encode_jpeg``'s defaults (quality 95, 4:2:0 chroma), which openvla's resize_image calls.
JPEG_QUALITY = 95
_MODEL_FILES = ("config.json",)
_WEIGHT_SUFFIXES = (".safetensors", ".bin")


def prompt_for(instruction: str) -> str:
    """Return OpenVLA's prompt for a task instruction."""
    return f"In: What action should the robot take to {instruction.lower()}?\nOut:"


def jpeg_round_trip(arr: np.ndarray) -> np.ndarray:
    """Return ``arr`` (H, W, 3) uint8 JPEG-encoded and decoded as openvla's ``resize_image`` does before resizing.

    openvla encodes with ``tf.image.encode_jpeg`` (quality 95, 4:2:0 chroma
    subsampling) and decodes with ``tf.io.decode_image``, to match the frames
    its RLDS dataset builder stored. Pillow's encoder (libjpeg-turbo) is given
    the same quality and subsampling; the decoders' inverse DCTs may differ by
    a level here and there.
    """
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="JPEG", quality=JPEG_QUALITY, subsampling="4:2:0")
    buf.seek(0)
    return np.asarray(Image.open(buf).convert("RGB"))


def center_crop_resize(arr: np.ndarray, crop_area: float = CROP_AREA) -> np.ndarray:
    """Return openvla's centre crop: ``crop_area`` of the image's area about its centre, resized back, as uint8.

    openvla's ``crop_and_resize`` converts to float32 in [0, 1], takes the box
    ``[(1 - s) / 2, (1 + s) / 2]`` with ``s = sqrt(crop_area)`` on both axes,
    and calls ``tf.image.crop_and_resize`` (bilinear, sampling the box's
    corners at pixel centres ``y1 (H - 1) + i (y2 - y1)(H - 1) / (h - 1)``),
    then clips to [0, 1] and converts back with ``convert_image_dtype``
    (times 255.5, saturated, truncated). The same arithmetic, in float32.
    """
    a = np.asarray(arr)
    h, w = a.shape[:2]
    img = a.astype(np.float32) * np.float32(1.0 / 255.0)
    side = np.clip(np.sqrt(np.float32(crop_area)), np.float32(0), np.float32(1))
    lo = (np.float32(1) - side) / np.float32(2)
    hi = lo + side

    def axis(n: int):  # the output has the input's size, so TF's (image - 1) / (crop - 1) is (n - 1) / (n - 1)
        scale = (hi - lo) * np.float32(n - 1) / np.float32(n - 1)
        pos = lo * np.float32(n - 1) + np.arange(n, dtype=np.float32) * scale
        first = np.floor(pos).astype(np.int64)
        return first, np.ceil(pos).astype(np.int64), (pos - first.astype(np.float32)).astype(np.float32)

    top, bottom, ylerp = axis(h)
    left, right, xlerp = axis(w)
    xl = xlerp[None, :, None]
    upper = img[top][:, left] + (img[top][:, right] - img[top][:, left]) * xl
    lower = img[bottom][:, left] + (img[bottom][:, right] - img[bottom][:, left]) * xl
    out = upper + (lower - upper) * ylerp[:, None, None]
    out = np.clip(out, np.float32(0), np.float32(1)) * np.float32(255.5)
    return np.clip(out, 0, 255).astype(np.uint8)


def preprocess_image(frame: np.ndarray, center_crop: bool = False):
    """Return the 224 x 224 RGB PIL image OpenVLA expects from an upright (H, W, 3) uint8 frame.

    The upright frame is robosuite's raw (OpenGL, bottom-up) frame flipped
    vertically; openvla's LIBERO evaluation rotates the raw frame by 180
    degrees (``img[::-1, ::-1]``, as its training data was), so the same
    rotation is applied to the raw frame here; then the JPEG round trip, the
    Lanczos resize to 224 and, with ``center_crop``, the centre crop.
    Pillow's Lanczos is the kernel of ``tf.image.resize(method="lanczos3",
    antialias=True)`` (3 lobes, widened by the downscale factor, normalised);
    Pillow rounds to 8 bits between its two passes where TensorFlow rounds
    once at the end, so a pixel may differ by a level.
    """
    from PIL import Image

    arr = np.asarray(frame)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8, got {arr.shape} {arr.dtype}")
    raw = arr[::-1]
    rotated = np.ascontiguousarray(raw[::-1, ::-1])
    img = Image.fromarray(jpeg_round_trip(rotated)).resize((IMAGE_SIZE, IMAGE_SIZE), Image.Resampling.LANCZOS)
    if center_crop:
        img = Image.fromarray(center_crop_resize(np.asarray(img)))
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


def checkpoint_unnorm_keys(p: Path) -> set[str] | None:
    """Return the unnorm keys a checkpoint folder has action statistics for, or None if it names none.

    Where openvla's ``get_vla`` finds them: ``dataset_statistics.json`` when
    present, else the config's ``norm_stats``.
    """
    import json

    for name, pick in (("dataset_statistics.json", lambda d: d), ("config.json", lambda d: d.get("norm_stats"))):
        f = p / name
        if f.is_file():
            try:
                stats = pick(json.loads(f.read_text(encoding="utf-8")))
            except (OSError, ValueError, AttributeError):
                continue
            if isinstance(stats, dict) and stats:
                return set(stats)
    return None


def check_openvla(path: str, trust_remote_code: bool = False, unnorm_key: str | None = None, **_options) -> Path:
    """Return the checkpoint folder if it can be loaded; raise PolicyError saying why not.

    Checked before any episode starts: the extra is installed, the path is a
    folder holding a model (config.json and weights), remote code is allowed
    (OpenVLA checkpoints carry their model code; loading runs it), and a
    given ``unnorm_key`` is one the checkpoint has statistics for (a LIBERO
    workcell's default key is checked when an episode binds the policy).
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
    keys = checkpoint_unnorm_keys(p)
    if unnorm_key is not None and keys is not None and unnorm_key not in keys:
        raise PolicyError(f"{p} has no action statistics for unnorm key {unnorm_key!r} (it has {', '.join(sorted(keys))})")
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
        self.unnorm_key_option = unnorm_key  # as given; None: the LIBERO suite's key (bind)
        self.unnorm_key = unnorm_key
        self.instruction_override = instruction
        self.center_crop = bool(center_crop)
        self.device = device
        self.dtype = dtype
        self.instruction = ""
        #: The episode's step budget (None: the workcell's); a LIBERO workcell's suite sets it (bind).
        self.step_budget: int | None = None

    def bind(self, spec) -> None:
        """Take the defaults openvla's LIBERO evaluation derives from the suite of a LIBERO workcell ``spec``.

        The unnorm key is the suite's name (``cfg.unnorm_key =
        cfg.task_suite_name``), or ``{suite}_no_noops`` where the checkpoint's
        ``norm_stats`` hold only that one, as the evaluation's check does;
        an explicit ``--unnorm-key`` wins. The step budget is the suite's
        :data:`TASK_MAX_STEPS`. The instruction is the workcell's, which
        for a LIBERO workcell is the task's language unless its file says
        otherwise. A home-built workcell leaves the options as given.
        Raises PolicyError when the checkpoint has no statistics for the key.
        """
        lib = getattr(spec, "libero", None)
        self.unnorm_key = self.unnorm_key_option
        self.step_budget = None
        if lib is None:
            return
        self.step_budget = TASK_MAX_STEPS.get(lib.suite)
        if self.unnorm_key is None:
            self.unnorm_key = lib.suite
            stats = getattr(self.model, "norm_stats", None)
            if isinstance(stats, dict) and lib.suite not in stats and f"{lib.suite}_no_noops" in stats:
                self.unnorm_key = f"{lib.suite}_no_noops"
        stats = getattr(self.model, "norm_stats", None)
        if isinstance(stats, dict) and self.unnorm_key not in stats:
            raise PolicyError(f"the checkpoint has no action statistics for unnorm key {self.unnorm_key!r} "
                              f"(it has {', '.join(sorted(stats)) or 'none'}); pass --unnorm-key")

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
        stats = p / "dataset_statistics.json"
        if stats.is_file():
            # As openvla's get_vla: a finetuned checkpoint's own action statistics (its
            # unnorm keys, e.g. libero_object) replace those of the config.
            import json

            model.norm_stats = json.loads(stats.read_text(encoding="utf-8"))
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
