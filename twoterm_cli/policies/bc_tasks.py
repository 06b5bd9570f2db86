"""Which shipped BC checkpoint ``--policy bc`` means on a workcell: one per task.

A clone imitates one scripted policy carrying one payload from one pick spot
to one place target; on another task it is off its demonstrations. So the
plain name ``bc`` resolves per workcell: to the shipped checkpoint whose
training workcell has the same **task**, which is the payload, the scripted
policy the demos came from (the workcell's own ``policy``), and the pick and
place spots. The modules are not part of the task: the clone never observes
them, and a workcell differing only in its modules is the situation it is
evaluated in. ``bc:PATH`` names a checkpoint explicitly and bypasses this
table.

Each checkpoint records the workcell it was trained on (``meta["workcell"]``,
with its content digest); :data:`SHIPPED` lists them, and a test checks that
every file's record agrees with its row and that every workcell the paper
protocol uses resolves.
"""

from __future__ import annotations

import functools

from .base import PolicyError

#: (training workcell, checkpoint file in twoterm_cli/policies/checkpoints/). Commands and seeds: docs/policies.md.
SHIPPED: tuple[tuple[str, str], ...] = (
    ("frontier_bench", "bc_frontier_bench.npz"),  # carton, scripted
    ("reach_can_72_196", "bc_can.npz"),  # can, scripted
    ("reach_bar_50_196", "bc_bar.npz"),  # bar welded below the wrist, scripted
    ("second_policy", "bc_bowl_arc.npz"),  # bowl, scripted_arc: the second (arc-route) policy's clone
    ("carried_bread", "bc_bread.npz"),
    ("carried_soda_can", "bc_soda_can.npz"),
    ("carried_cereal", "bc_cereal.npz"),
    # LIBERO tasks (a LIBERO workcell's task is its own object, pick and goal in the suite's init state):
    ("libero_frontier_bench", "bc_libero_frontier_bench.npz"),  # bbq sauce, scripted (libero_object task 3)
    ("libero_second_policy", "bc_libero_bowl_arc.npz"),  # black bowl, scripted_arc (libero_spatial task 1)
)


def task_of(spec) -> tuple:
    """Return the task of workcell ``spec``: (payload, demo policy, pick mm, place mm), rounded to 0.1 mm."""
    mm = lambda xy: tuple(round(v * 1000.0, 1) for v in xy)  # noqa: E731
    return (spec.payload, spec.policy, mm(spec.pick_m), mm(spec.place_m))


def describe_task(task: tuple) -> str:
    """Return a task as one line of text."""
    payload, policy, pick, place = task
    xy = lambda p: f"({p[0]:g}, {p[1]:g}) mm"  # noqa: E731
    return f"{payload} by {policy} from {xy(pick)} to {xy(place)}"


def is_libero_row(workcell: str) -> bool:
    """Whether a :data:`SHIPPED` row's training workcell is a LIBERO one (the built-in ones are named ``libero_*``)."""
    return workcell.startswith("libero_")


@functools.lru_cache(maxsize=2)
def _tasks(libero: bool) -> dict[tuple, tuple[str, str]]:
    # Cached: a report labels every row and arm, and each call would load all the shipped workcells again.
    from ..workcells.spec import load

    # A home-built workcell is matched against the home-built rows only, so `--policy bc` there never reads
    # LIBERO's files (the libero extra may not be installed); a LIBERO one against the LIBERO rows.
    return {task_of(load(w)): (w, f) for w, f in SHIPPED if is_libero_row(w) == libero}


def checkpoint_file(spec) -> str:
    """Return the shipped checkpoint's file name for workcell ``spec``'s task; PolicyError if none is shipped."""
    hit = _tasks(getattr(spec, "libero", None) is not None).get(task_of(spec))
    if hit is None:
        raise PolicyError(f"no shipped BC checkpoint for workcell {spec.name!r} (task: {describe_task(task_of(spec))}); "
                          f"train one (twoterm policy train --workcell {spec.name} --out bc.npz) and use --policy bc:bc.npz")
    return hit[1]


def clone_label(spec) -> str:
    """Return the display label of the shipped clone ``--policy bc`` means on workcell ``spec``; PolicyError if none.

    It names the clone's own task (its training workcell's payload and demo
    policy), e.g. "BC clone of carton (scripted demos)", so a table of a bench
    run on the carton's clone says so. A display label only: an arm's
    identity holds the checkpoint's digest, never this text.
    """
    from ..workcells.spec import load

    trained_on = {f: w for w, f in SHIPPED}[checkpoint_file(spec)]
    t = load(trained_on)
    return f"BC clone of {t.payload} ({t.policy} demos)"


def checkpoint_for(spec) -> str:
    """Return the path of the shipped checkpoint for workcell ``spec``'s task; PolicyError if none is shipped."""
    from .._resources import policy_checkpoints_dir

    return str(policy_checkpoints_dir() / checkpoint_file(spec))
