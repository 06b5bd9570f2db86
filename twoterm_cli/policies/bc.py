"""A frozen behaviour-cloning policy: an MLP on low-dimensional observations, run in pure numpy.

The network was trained (with torch, :mod:`twoterm_cli.running.training`) to imitate
the scripted policy; at run time only numpy is needed. Its inputs are what a
camera-free learned policy could observe (:data:`FEATURES`): end-effector
pose, gripper fingers, payload pose and the place target, read from
:class:`~twoterm_cli.workcells.env.Observation`, which holds no module or
terminal geometry and nothing of the filter. No time or phase input: a
fallback that holds the arm does not advance a clock the policy reads, the
policy sees only where it is.

A checkpoint is one ``.npz`` file (:func:`save_checkpoint`): the layer
weights, the observation and action normalisation, a JSON ``meta`` record
(format version, architecture, feature names, training seed and settings,
demo count) and the demo seeds, plus ``content_hash``, the SHA-256 of every
other array (names, dtypes, shapes, bytes). The content hash is the policy's
digest in an arm's identity and is checked on every load, so a changed or
truncated file is refused rather than run.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path

import numpy as np

from .base import PolicyError

#: The checkpoint layout this module reads and writes.
FORMAT_VERSION = 1
KIND = "twoterm-bc"
#: The observation vector, in order (metres; quaternions xyzw with w >= 0; heights above the bench).
FEATURES = (
    "eef_x", "eef_y", "eef_z_bench",
    "eef_qx", "eef_qy", "eef_qz", "eef_qw",
    "finger_0", "finger_1",
    "payload_x", "payload_y", "payload_z_bench",
    "payload_qx", "payload_qy", "payload_qz", "payload_qw",
    "place_x", "place_y",
    "payload_minus_eef_x", "payload_minus_eef_y", "payload_minus_eef_z",
    "place_minus_payload_x", "place_minus_payload_y",
)
ACTION_DIM = 7  # [dx, dy, dz, drx, dry, drz, gripper]
_REQUIRED = ("meta", "content_hash", "obs_mean", "obs_std", "act_mean", "act_std", "demo_seeds")


def _canonical_quat(q: np.ndarray) -> np.ndarray:
    # q and -q are one rotation; a network must not see two inputs for it.
    q = np.asarray(q, dtype=float)
    return -q if q[3] < 0 else q


def features(obs) -> np.ndarray:
    """Return the (len(FEATURES),) observation vector of ``obs`` (an Observation); metres.

    Reads only the robot, the payload and the place target: the Observation
    type has no module, terminal or filter field to read.
    """
    eef, pay, place = np.asarray(obs.eef_pos, float), np.asarray(obs.payload_pos, float), np.asarray(obs.place_pos, float)
    z0 = float(obs.bench_z)
    return np.concatenate([
        [eef[0], eef[1], eef[2] - z0], _canonical_quat(obs.eef_quat), np.asarray(obs.gripper_qpos, float)[:2],
        [pay[0], pay[1], pay[2] - z0], _canonical_quat(obs.payload_quat), place[:2],
        pay - eef, place[:2] - pay[:2],
    ])


# -- the network ---------------------------------------------------------------------------------

class MLP:
    """A ReLU multilayer perceptron in numpy: normalised features in, normalised action chunk out."""

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray]):
        self.weights = [np.asarray(w, dtype=np.float64) for w in weights]  # (out, in), torch's layout
        self.biases = [np.asarray(b, dtype=np.float64) for b in biases]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Return the network output for ``x`` of shape (..., in)."""
        h = x
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w.T + b
            if i < last:
                h = np.maximum(h, 0.0)
        return h


# -- checkpoints ---------------------------------------------------------------------------------

def _c_order(a) -> np.ndarray:
    # np.ascontiguousarray would turn a 0-d array (the meta string) into a 1-d one.
    a = np.asarray(a)
    return a if a.flags.c_contiguous else a.copy(order="C")


def content_hash(arrays: dict[str, np.ndarray]) -> str:
    """Return the hex SHA-256 of ``arrays`` (every name but 'content_hash'), by name, dtype, shape and bytes."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        if name == "content_hash":
            continue
        a = _c_order(arrays[name])
        h.update(f"{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_checkpoint(path: str | Path, arrays: dict[str, np.ndarray]) -> str:
    """Write ``arrays`` (plus their content hash) as a byte-reproducible ``.npz``; return the content hash.

    ``numpy.savez`` stamps each member with the current time, so the same
    weights would give different bytes; here every member has a fixed date
    and is stored uncompressed, in name order.
    """
    arrays = dict(arrays)
    arrays["content_hash"] = np.array(content_hash(arrays))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as z:
        for name in sorted(arrays):
            data = io.BytesIO()
            np.lib.format.write_array(data, _c_order(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            z.writestr(info, data.getvalue())
    path.write_bytes(buf.getvalue())
    return str(arrays["content_hash"])


class Checkpoint:
    """A validated BC checkpoint: the network, the normalisation and the training record."""

    def __init__(self, path: Path, arrays: dict[str, np.ndarray], meta: dict):
        self.path = path
        self.arrays = arrays
        self.meta = meta
        self.digest = str(arrays["content_hash"])
        n = meta["layers"]
        self.net = MLP([arrays[f"w{i}"] for i in range(n)], [arrays[f"b{i}"] for i in range(n)])
        self.obs_mean, self.obs_std = arrays["obs_mean"].astype(float), arrays["obs_std"].astype(float)
        self.act_mean, self.act_std = arrays["act_mean"].astype(float), arrays["act_std"].astype(float)
        self.chunk = int(meta["chunk"])
        self.demo_seeds = arrays["demo_seeds"]


def _bad(path, why: str) -> PolicyError:
    return PolicyError(f"BC checkpoint {path}: {why}")


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Return the checkpoint at ``path``; raise PolicyError if it is missing, corrupt or incompatible."""
    p = Path(path).expanduser()
    if not p.exists():
        raise PolicyError(f"BC checkpoint not found: {path}")
    if not p.is_file():
        raise _bad(path, "not a file")
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # a zip, npy or pickle refusal: all mean the file is not a checkpoint
        raise _bad(path, f"not a readable .npz checkpoint ({type(exc).__name__}: {exc})") from None
    missing = [k for k in _REQUIRED if k not in arrays]
    if missing:
        raise _bad(path, f"not a BC checkpoint: missing {', '.join(missing)}")
    if str(arrays["content_hash"]) != content_hash(arrays):
        raise _bad(path, "content hash does not match its contents (the file is corrupt or was edited)")
    try:
        meta = json.loads(str(arrays["meta"]))
    except ValueError:
        raise _bad(path, "meta is not JSON") from None
    except RecursionError:  # JSON nested thousands deep
        raise _bad(path, "meta is nested too deep to read") from None
    if not isinstance(meta, dict) or meta.get("kind") != KIND:
        raise _bad(path, f"not a {KIND} checkpoint")
    if meta.get("format_version") != FORMAT_VERSION:
        raise _bad(path, f"format version {meta.get('format_version')!r}; this twoterm reads version {FORMAT_VERSION}"
                         " (retrain it with twoterm policy train)")
    feats = meta.get("features", ())
    if not isinstance(feats, list) or tuple(feats) != FEATURES:
        named = f"{len(feats)} named" if isinstance(feats, list) else f"not a list: {type(feats).__name__}"
        raise _bad(path, f"meta.features: trained on other observation features ({named}); "
                         f"this twoterm builds {len(FEATURES)} (retrain it with twoterm policy train)")
    _check_meta(path, meta)
    _check_shapes(path, arrays, meta)
    if arrays["demo_seeds"].ndim != 1 or arrays["demo_seeds"].dtype.kind not in "iu":
        raise _bad(path, f"demo_seeds must be a list of integers, got {arrays['demo_seeds'].dtype} of shape "
                         f"{arrays['demo_seeds'].shape}")
    return Checkpoint(p, arrays, meta)


def _check_meta(path, meta: dict) -> None:
    """Refuse a meta record whose fields (those the policy and `policy show` read) have the wrong type or range."""
    def whole(v):
        return isinstance(v, int) and not isinstance(v, bool)

    def number(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    checks = {
        "layers": lambda v: whole(v) and 1 <= v <= 64, "chunk": lambda v: whole(v) and 1 <= v <= 1000,
        "action_dim": lambda v: v == ACTION_DIM, "activation": lambda v: v == "relu",
        "hidden": lambda v: isinstance(v, list) and all(whole(h) and h >= 1 for h in v),
        "constant_actions": lambda v: isinstance(v, list) and all(whole(i) and 0 <= i < ACTION_DIM for i in v),
        "demos_run": lambda v: whole(v) and v >= 0, "demos_kept": lambda v: whole(v) and v >= 0,
        "samples": lambda v: whole(v) and v >= 0, "final_loss": number,
        "torch": lambda v: isinstance(v, str), "workcell": lambda v: isinstance(v, str),
        "train": lambda v: isinstance(v, dict) and whole(v.get("seed")) and whole(v.get("epochs")),
    }
    for k, ok in checks.items():
        if k not in meta:
            raise _bad(path, f"meta.{k} is missing")
        if not ok(meta[k]):
            shown = repr(meta[k])
            raise _bad(path, f"meta.{k} is invalid: {shown if len(shown) <= 60 else shown[:57] + '...'}")


def _check_shapes(path, arrays: dict, meta: dict) -> None:
    n, chunk = meta.get("layers"), meta.get("chunk")
    if not isinstance(n, int) or n < 1 or not isinstance(chunk, int) or chunk < 1:
        raise _bad(path, f"bad architecture in meta: layers={n!r}, chunk={chunk!r}")
    F, A = len(FEATURES), ACTION_DIM
    for name, a in sorted(arrays.items()):
        if name not in ("meta", "content_hash") and a.dtype.kind not in "fiu":
            raise _bad(path, f"{name} holds {a.dtype} values; a checkpoint's arrays hold real numbers")
    for name, shape in (("obs_mean", (F,)), ("obs_std", (F,)), ("act_mean", (A,)), ("act_std", (A,))):
        if arrays[name].shape != shape:
            raise _bad(path, f"{name} has shape {arrays[name].shape}, expected {shape}")
    width = F
    for i in range(n):
        w, b = arrays.get(f"w{i}"), arrays.get(f"b{i}")
        if w is None or b is None:
            raise _bad(path, f"missing layer {i} of {n}")
        if w.ndim != 2 or w.shape[1] != width or b.shape != (w.shape[0],):
            raise _bad(path, f"layer {i} has weight {w.shape} and bias {b.shape}; its input must be {width} wide")
        width = w.shape[0]
    if width != A * chunk:
        raise _bad(path, f"the network outputs {width} values, expected {A} x chunk {chunk}")
    for name, a in arrays.items():
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise _bad(path, f"{name} holds non-finite values")
    if np.any(arrays["obs_std"] <= 0) or np.any(arrays["act_std"] <= 0):
        raise _bad(path, "a normalisation scale is not positive")


# -- the policy ----------------------------------------------------------------------------------

class BCPolicy:
    """The frozen behaviour-cloning policy: one forward pass per control step, pure numpy.

    With an action chunk of k > 1 the network predicts the next k actions;
    the policy executes the first one's translation and rotation (receding
    horizon: it re-plans every step, so a fallback's correction is seen at
    once) and the gripper the chunk's majority asks for.
    """

    name = "bc"
    needs_image = False
    settle_steps = 0

    def __init__(self, ckpt: Checkpoint):
        self.ckpt = ckpt
        self._const = ckpt.meta.get("constant_actions", [])  # action dims that never varied in the demos

    @classmethod
    def load(cls, path: str | Path) -> "BCPolicy":
        """Return the policy of the checkpoint at ``path`` (validated)."""
        return cls(load_checkpoint(path))

    def reset(self, seed: int, instruction: str) -> None:
        pass  # deterministic and memoryless: nothing to draw or clear

    def get_state(self) -> dict:
        return {}

    def set_state(self, state: dict) -> None:
        pass

    def act(self, obs) -> np.ndarray:
        c = self.ckpt
        x = (features(obs) - c.obs_mean) / c.obs_std
        chunk = c.net(x).reshape(c.chunk, ACTION_DIM) * c.act_std + c.act_mean
        y = chunk[0].copy()
        y[self._const] = c.act_mean[self._const]
        # The demos' gripper is +-1 and switches where a hidden per-episode draw (grasp height,
        # release height) says, so one step's regression stays on the majority side and never
        # switches. The chunk looks ahead: close (open) once most of the next k steps would be closed.
        y[6] = 1.0 if chunk[:, 6].mean() >= 0.0 else -1.0
        return y


def shipped_checkpoint() -> str:
    """Return the path of the checkpoint shipped inside the package (trained on frontier_bench)."""
    from .._resources import policy_checkpoints_dir

    return str(policy_checkpoints_dir() / "bc_frontier_bench.npz")


def check_bc(path) -> None:
    """Raise PolicyError unless ``path`` is a loadable BC checkpoint."""
    load_checkpoint(path)


def bc_digest(path) -> str:
    """Return the checkpoint's content hash (the policy's digest in an arm's identity)."""
    return load_checkpoint(path).digest
