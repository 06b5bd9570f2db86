"""twoterm policy: train a behaviour-cloning policy from scripted demos, show a checkpoint."""

from __future__ import annotations

import json
from typing import Annotated, Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from .common import app_quiet, err, handles_errors, out, say

app = typer.Typer(help="Train a behaviour-cloning policy from the scripted policy's demos, or show a checkpoint.",
                  no_args_is_help=True)


@app.command()
@handles_errors
def train(
    out_path: Annotated[str, typer.Option("--out", metavar="PATH", help="The checkpoint to write (.npz); the loss curve goes beside it (.loss.png).")],
    workcell: Annotated[str, typer.Option("--workcell", metavar="NAME|PATH", help="The workcell the demos run on.")] = "frontier_bench",
    demos: Annotated[int, typer.Option("--demos", help="Scripted episodes to run; the successful ones are kept.")] = 200,
    epochs: Annotated[int, typer.Option("--epochs", help="Training epochs.")] = 60,
    seed: Annotated[int, typer.Option("--seed", help="Training seed (initial weights, minibatch order).")] = 0,
    hidden: Annotated[str, typer.Option("--hidden", metavar="W,W", help="Hidden layer widths.")] = "256,256",
    chunk: Annotated[int, typer.Option("--chunk", help="Actions predicted per step (the first is executed; the gripper follows their majority).")] = 10,
    workers: Annotated[Optional[int], typer.Option("--workers", "-j", metavar="N", show_default="all cores",
                                                   help="Processes collecting demos (training is one thread); the checkpoint is the same for any count.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", metavar="", help="No progress display.")] = False,
) -> None:
    """Collect scripted demos, train the BC network with torch on the CPU, write a frozen checkpoint.

    The same command writes a byte-identical checkpoint. Example:
    twoterm policy train --workcell frontier_bench --demos 200 --out bc.npz
    """
    from ..running.training import TrainConfig, TrainingError, train_policy

    try:
        widths = tuple(int(w) for w in hidden.split(","))
    except ValueError:
        raise TrainingError(f"--hidden must be comma-separated integers, got {hidden!r}") from None
    if workers is None:
        from ..running.executor import default_workers

        workers = min(default_workers(), 64)
    if not 1 <= workers <= 64:
        raise TrainingError(f"--workers must be an integer from 1 to 64, got {workers}")
    cfg = TrainConfig(workcell=workcell, demos=demos, epochs=epochs, seed=seed, hidden=widths, chunk=chunk)
    cfg.validate()
    quiet = app_quiet(quiet)
    bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("{task.fields[info]}", markup=False), TimeElapsedColumn(),
                   console=err, disable=quiet or not err.is_terminal)
    with bar:
        d_task = bar.add_task("demos", total=demos, info="")
        e_task = bar.add_task("epochs", total=epochs, info="", start=False)

        def on_demo(done, kept, total):
            bar.update(d_task, completed=done, info=f"{kept} kept")

        def on_epoch(epoch, total, loss):
            if epoch == 1:
                bar.start_task(e_task)
            bar.update(e_task, completed=epoch, info=f"loss {loss:.4g}")

        r = train_policy(out_path, cfg, workers=workers, demo_progress=on_demo, epoch_progress=on_epoch)
    say(f"kept {r.demos_kept} of {r.demos_run} demos ({r.samples} steps); final loss {r.final_loss:.4g}")
    say(f"wrote {r.path} (content hash {r.digest[:16]}) and {r.plot}")
    say(f"use it with --policy bc:{r.path}")


@app.command()
@handles_errors
def show(
    path: Annotated[str, typer.Argument(help="A BC checkpoint (.npz), or 'bc' for the shipped one.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the checkpoint's record as JSON.")] = False,
) -> None:
    """Validate a BC checkpoint and print its record: architecture, training, demos, content hash."""
    from ..policies.bc import load_checkpoint, shipped_checkpoint
    from ..running.training import train_command

    c = load_checkpoint(shipped_checkpoint() if path == "bc" else path)
    m = c.meta
    info = {
        "path": str(c.path), "content_hash": c.digest, "workcell": m.get("workcell"),
        "architecture": f"MLP {len(m['features'])} -> {' -> '.join(str(h) for h in m['hidden'])} -> "
                        f"{m['action_dim']} x {m['chunk']} ({m['activation']})",
        "features": m["features"], "chunk": m["chunk"], "training_seed": m["train"]["seed"],
        "epochs": m["train"]["epochs"], "demos_run": m["demos_run"], "demos_kept": m["demos_kept"],
        "demo_seeds": f"{int(c.demo_seeds.min())}..{int(c.demo_seeds.max())}" if len(c.demo_seeds) else "",
        "samples": m["samples"], "final_loss": m["final_loss"], "torch": m["torch"],
        "demo_policy": m.get("demo_policy", "scripted"), "command": train_command(m),
    }
    if as_json:
        out.print_json(json.dumps(info))
        return
    for k, v in info.items():
        say((f"{k:>14}", "bold"), "  ", ", ".join(v) if isinstance(v, list) else str(v))
