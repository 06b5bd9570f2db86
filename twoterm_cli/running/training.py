"""Behaviour cloning from the scripted policy: collect demos, train an MLP with torch on the CPU, freeze it.

:func:`collect_demos` runs the scripted policy unfiltered on a workcell and
keeps the successful episodes. The scripted policy executes its command plus
per-step Gaussian noise (drawn from the episode seed); the recorded label is
the command *without* that noise, replayed from the policy's own generator.
So the demos visit states off the clean path and label each with the
scripted policy's correction back to it: DART-style noise injection (Laskey
et al., 2017), which teaches the clone to recover from the small deviations
a fallback or its own errors cause.

:func:`train` fits the network deterministically (seeded, one thread,
deterministic algorithms) and :func:`train_policy` writes the frozen
checkpoint (:mod:`twoterm_cli.policies.bc`): the same arguments give a
byte-identical file.
"""

from __future__ import annotations

import copy
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import InputError
from ..policies.bc import ACTION_DIM, FEATURES, FORMAT_VERSION, KIND, features, save_checkpoint

#: Demo seeds start here, far from the evaluation seeds (0 upwards), so no evaluated episode was a demo.
DEMO_SEED_START = 1_000_000
_MAX_DEMOS = 100_000


class TrainingError(InputError):
    """Training arguments are invalid, or the demos gave nothing to learn from."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a checkpoint (all of it is stored in the checkpoint)."""

    workcell: str = "frontier_bench"
    demos: int = 200  # scripted episodes run; the successful ones are kept
    demo_seed_start: int = DEMO_SEED_START
    hidden: tuple[int, ...] = (256, 256)
    chunk: int = 10  # actions predicted per step (the first is executed; the gripper follows the majority)
    epochs: int = 60
    batch: int = 256
    lr: float = 1e-3
    weight_decay: float = 0.0
    seed: int = 0  # the training seed: initial weights and minibatch order

    def validate(self) -> None:
        def whole(v, lo, hi, what):
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise TrainingError(f"{what} must be an integer from {lo} to {hi}, got {v!r}")

        whole(self.demos, 1, _MAX_DEMOS, "--demos")
        whole(self.epochs, 1, 10_000, "--epochs")
        whole(self.seed, 0, 2**31 - 1, "--seed")
        whole(self.chunk, 1, 50, "--chunk")
        whole(self.batch, 1, 1 << 20, "--batch")
        whole(self.demo_seed_start, 0, 2**62, "--demo-seed-start")
        if not self.hidden or any(isinstance(h, bool) or not isinstance(h, int) or not 1 <= h <= 4096 for h in self.hidden):
            raise TrainingError(f"--hidden must be layer widths from 1 to 4096, got {list(self.hidden)!r}")
        if not (isinstance(self.lr, (int, float)) and 0 < self.lr < 1):
            raise TrainingError(f"--lr must be in (0, 1), got {self.lr!r}")


@dataclass
class Demos:
    """Kept demonstrations: per-step features and clean labels, and the episode each step came from."""

    obs: np.ndarray  # (N, len(FEATURES))
    act: np.ndarray  # (N, 7): the scripted command without its exploration noise
    episode: np.ndarray  # (N,) index into ``seeds``
    seeds: list[int] = field(default_factory=list)  # the kept (successful) demo seeds
    run: int = 0  # episodes run

    @property
    def kept(self) -> int:
        return len(self.seeds)


def clean_action(policy, obs) -> tuple[np.ndarray, np.ndarray]:
    """Return (executed action, label) of one scripted step: the label is the action less its noise.

    The scripted policy's first draw of a step is its translation noise; a
    copy of its generator replays that draw.
    """
    replay = np.random.default_rng()
    replay.bit_generator.state = copy.deepcopy(policy._rng.bit_generator.state)
    noise = replay.normal(0.0, policy.params.noise, 3)
    action = np.asarray(policy.act(obs), dtype=float)
    label = action.copy()
    label[:3] -= noise
    return action, label


def demo_episode(workcell, policy, seed: int) -> tuple[bool, np.ndarray, np.ndarray]:
    """Run one unfiltered scripted episode; return (success, features (T, F), labels (T, 7))."""
    from ..rollout.episodes import start_episode

    start = start_episode(workcell, policy, seed, None, None)
    obs, xs, ys = start.obs, [], []
    for _ in range(start.steps):
        action, label = clean_action(policy, obs)
        xs.append(features(obs))
        ys.append(label)
        obs = workcell.step(action)
        if workcell.success():
            return True, np.array(xs), np.array(ys)
    return False, np.array(xs), np.array(ys)


_WORKER: dict = {}


def _close_workers() -> None:
    for wc in _WORKER.values():
        wc.close()
    _WORKER.clear()


#: The policies demos can come from: a workcell's own ``policy`` must be one of them.
DEMO_POLICIES = ("scripted", "scripted_arc")


def _demo_policy(name: str):
    from ..policies.scripted import ScriptedArc, ScriptedPickPlace

    return {"scripted": ScriptedPickPlace, "scripted_arc": ScriptedArc}[name]()


def _demo_chunk(args) -> list[tuple[int, bool, np.ndarray, np.ndarray]]:
    spec_data, seeds = args
    from threadpoolctl import threadpool_limits

    from ..workcells.env import SimulationError, Workcell
    from ..workcells.spec import WorkcellSpec

    threadpool_limits(1)
    key = json.dumps(spec_data, sort_keys=True)
    if key not in _WORKER:
        _close_workers()
        _WORKER[key] = Workcell(WorkcellSpec.from_data(spec_data), backend="lean")
    wc, out = _WORKER[key], []
    for s in seeds:
        try:
            ok, x, y = demo_episode(wc, _demo_policy(spec_data["policy"]), s)
        except SimulationError:
            ok, x, y = False, np.zeros((0, len(FEATURES))), np.zeros((0, ACTION_DIM))
        out.append((s, ok, x, y))
    return out


def collect_demos(spec, n: int, seed_start: int = DEMO_SEED_START, workers: int = 1,
                  progress: Callable[[int, int, int], None] | None = None) -> Demos:
    """Run ``n`` episodes of ``spec``'s own scripted policy (lean backend) and return the successful ones.

    Episodes run in ``workers`` processes, in chunks; the result is in seed
    order whatever the worker count. ``progress(done, kept, n)`` after each chunk.
    """
    if spec.policy not in DEMO_POLICIES:
        raise TrainingError(f"workcell {spec.name!r} names policy {spec.policy!r}; demos come from its own scripted "
                            f"policy, one of {', '.join(DEMO_POLICIES)}")
    seeds = list(range(seed_start, seed_start + n))
    chunks = [seeds[i:i + 8] for i in range(0, n, 8)]
    data = spec.to_data()
    results: dict[int, tuple] = {}

    def take(batch):
        for s, ok, x, y in batch:
            results[s] = (ok, x, y)
        if progress is not None:
            progress(len(results), sum(1 for r in results.values() if r[0]), n)

    if workers <= 1:
        for c in chunks:
            take(_demo_chunk((data, c)))
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        ctx = mp.get_context("fork" if hasattr(os, "fork") else "spawn")
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            for batch in pool.map(_demo_chunk, [(data, c) for c in chunks]):
                take(batch)
    _close_workers()  # the serial path built its simulator in this process
    kept = [s for s in seeds if results[s][0]]
    if not kept:
        raise TrainingError(f"none of the {n} scripted demos on {spec.name!r} succeeded: nothing to learn from")
    xs = [results[s][1] for s in kept]
    ys = [results[s][2] for s in kept]
    ep = np.concatenate([np.full(len(x), i) for i, x in enumerate(xs)])
    return Demos(np.concatenate(xs), np.concatenate(ys), ep, kept, n)


def chunk_targets(act: np.ndarray, episode: np.ndarray, chunk: int) -> np.ndarray:
    """Return (N, 7 * chunk): each step's next ``chunk`` labels, the episode's last repeated past its end."""
    if chunk == 1:
        return act
    out = np.empty((len(act), chunk, act.shape[1]))
    idx = np.arange(len(act))
    last = np.empty(len(act), dtype=int)
    ends = np.flatnonzero(np.diff(episode, append=-1))  # last step index of each episode
    for lo, hi in zip(np.concatenate([[0], ends[:-1] + 1]), ends):
        last[lo:hi + 1] = hi
    for k in range(chunk):
        out[:, k] = act[np.minimum(idx + k, last)]
    return out.reshape(len(act), -1)


def _normaliser(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = x.mean(axis=0)
    std = x.std(axis=0)
    return mean, np.where(std > 1e-8, std, 1.0)  # a constant input or output keeps scale 1


def train(demos: Demos, cfg: TrainConfig, progress: Callable[[int, int, float], None] | None = None) -> dict:
    """Fit the MLP on ``demos``; return the checkpoint arrays (weights, normalisation, meta, demo seeds).

    Deterministic: torch is seeded with ``cfg.seed``, runs one thread with
    deterministic algorithms, and the minibatch order comes from a generator
    seeded the same way. ``progress(epoch, epochs, mean loss)`` after each epoch.
    """
    try:
        import torch
    except ImportError:
        raise TrainingError("training needs torch: pip install torch==2.13.0 (CPU) then pip install 'twoterm[learn]'") from None

    torch.manual_seed(cfg.seed)
    deterministic = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        obs_mean, obs_std = _normaliser(demos.obs)
        act_mean, act_std = _normaliser(demos.act)
        x = torch.tensor((demos.obs - obs_mean) / obs_std, dtype=torch.float32)
        y_raw = chunk_targets(demos.act, demos.episode, cfg.chunk)
        y = torch.tensor((y_raw - np.tile(act_mean, cfg.chunk)) / np.tile(act_std, cfg.chunk), dtype=torch.float32)
        widths = [len(FEATURES), *cfg.hidden, ACTION_DIM * cfg.chunk]
        layers: list = []
        for i in range(len(widths) - 1):
            layers.append(torch.nn.Linear(widths[i], widths[i + 1]))
            if i < len(widths) - 2:
                layers.append(torch.nn.ReLU())
        net = torch.nn.Sequential(*layers)
        opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs)
        gen = torch.Generator().manual_seed(cfg.seed)
        n, losses = len(x), []
        for epoch in range(cfg.epochs):
            perm = torch.randperm(n, generator=gen)
            total = 0.0
            for i in range(0, n, cfg.batch):
                b = perm[i:i + cfg.batch]
                loss = torch.nn.functional.mse_loss(net(x[b]), y[b])
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(b)
            sched.step()
            losses.append(total / n)
            if progress is not None:
                progress(epoch + 1, cfg.epochs, losses[-1])
        linears = [m for m in net if isinstance(m, torch.nn.Linear)]
        arrays = {}
        for i, m in enumerate(linears):
            arrays[f"w{i}"] = m.weight.detach().numpy().astype(np.float32)
            arrays[f"b{i}"] = m.bias.detach().numpy().astype(np.float32)
        version = torch.__version__
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)
    constant = [int(i) for i in np.flatnonzero(demos.act.std(axis=0) <= 1e-8)]
    meta = {
        "kind": KIND, "format_version": FORMAT_VERSION, "features": list(FEATURES), "action_dim": ACTION_DIM,
        "layers": len(widths) - 1, "hidden": list(cfg.hidden), "activation": "relu", "chunk": cfg.chunk,
        "constant_actions": constant, "train": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
        "demos_run": demos.run, "demos_kept": demos.kept, "samples": int(len(demos.obs)), "torch": version,
        "final_loss": losses[-1],
    }
    arrays.update(obs_mean=obs_mean, obs_std=obs_std, act_mean=act_mean, act_std=act_std,
                  demo_seeds=np.array(demos.seeds, dtype=np.int64), loss=np.array(losses),
                  meta=np.array(json.dumps(meta, sort_keys=True)))
    return arrays


def train_command(meta: dict) -> str:
    """Return the ``twoterm policy train`` command that rebuilds a checkpoint from its ``meta`` record.

    Every option that decides the file is in ``meta["train"]`` (the others,
    ``--workers`` and ``--out``, do not change a byte); the demos' policy is the
    workcell's own.
    """
    t = meta["train"]
    d = TrainConfig()
    args = [f"--workcell {meta.get('workcell', t['workcell'])}", f"--demos {t['demos']}", f"--epochs {t['epochs']}",
            f"--seed {t['seed']}", f"--hidden {','.join(str(h) for h in t['hidden'])}", f"--chunk {t['chunk']}"]
    odd = [k for k in ("batch", "lr", "weight_decay", "demo_seed_start") if t.get(k) != getattr(d, k)]
    note = f"  # not CLI options, set in TrainConfig: {', '.join(f'{k}={t[k]}' for k in odd)}" if odd else ""
    return "twoterm policy train " + " ".join(args) + " --out CHECKPOINT.npz" + note


def plot_loss(losses, path: str | Path, title: str) -> None:
    """Write the training-loss curve (log scale) as a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
    ax.plot(np.arange(1, len(losses) + 1), losses)
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("training MSE (normalised actions)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


@dataclass
class TrainResult:
    """What :func:`train_policy` wrote."""

    path: Path
    plot: Path
    digest: str
    demos_run: int
    demos_kept: int
    samples: int
    final_loss: float


def train_policy(out: str | Path, cfg: TrainConfig, workers: int = 1,
                 demo_progress: Callable[[int, int, int], None] | None = None,
                 epoch_progress: Callable[[int, int, float], None] | None = None) -> TrainResult:
    """Collect demos, train, and write the checkpoint at ``out`` with its loss curve beside it."""
    from ..workcells.spec import load

    cfg.validate()
    out = Path(out)
    if out.suffix != ".npz":
        raise TrainingError(f"--out must name a .npz file, got {str(out)!r}")
    if out.exists() and out.is_dir():
        raise TrainingError(f"--out {str(out)!r} is a folder; name a .npz file")
    spec = load(cfg.workcell)
    demos = collect_demos(spec, cfg.demos, cfg.demo_seed_start, workers, demo_progress)
    arrays = train(demos, cfg, epoch_progress)
    meta = json.loads(str(arrays["meta"]))
    meta["workcell"] = spec.name
    meta["workcell_digest"] = spec.digest
    if spec.policy != "scripted":
        # Recorded only when it is not the default, so a checkpoint trained before demos could come
        # from another policy (bc_frontier_bench.npz) is still rebuilt byte for byte.
        meta["demo_policy"] = spec.policy
    arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
    digest = save_checkpoint(out, arrays)
    plot = out.with_suffix(".loss.png")
    plot_loss(arrays["loss"], plot, f"BC on {spec.name}: {demos.kept}/{demos.run} demos, seed {cfg.seed}")
    return TrainResult(out, plot, digest, demos.run, demos.kept, int(len(demos.obs)), float(arrays["loss"][-1]))
