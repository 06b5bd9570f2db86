"""A workcell as a commented TOML template: what ``twoterm workcells init`` writes.

The template is the spec written back in the file's own units (millimetres,
degrees), every field present (defaults included) with a comment giving its
unit and valid range, so a researcher edits numbers instead of looking up
field names. It loads back to the same content (``load(template) == spec``).

``workcells init`` writes it with ``fill_in=True``: the description and the
condition are the new workcell's to say, not the source's (a copied
"frontier" or "carried" would file an edited workcell under the source's
table), so they are left marked ``FILL IN`` (the description) and ``custom``
(the condition no paper table claims), with the source's values in a comment.
"""

from __future__ import annotations

import json

from .spec import BENCH_HALF_M, LIMITS, PAYLOADS, REACH_M, WorkcellSpec


def _num(v: float) -> str:
    # Shortest text that reads back to the same float; integers without ".0".
    r = round(float(v), 6)
    return str(int(r)) if r == int(r) else repr(r)


def _vec(vs) -> str:
    return "[" + ", ".join(_num(v) for v in vs) + "]"


def _str(s: str) -> str:
    return json.dumps(s, ensure_ascii=False)  # a JSON string is a valid TOML basic string


#: What marks a field of an ``init`` template that the user is to fill in.
FILL_IN = "FILL IN"
#: The condition of a workcell no paper table claims (the loader's default).
CUSTOM_CONDITION = "custom"


def _labels(spec: WorkcellSpec, name: str, fill_in: bool) -> list[str]:
    conditions = "frontier, narrow, fixed, multi, held_out, second_policy, reach, carried"
    if not fill_in:
        return [
            "# One line for `twoterm workcells` (a label, not part of an arm's identity).",
            f"description = {_str(spec.description or spec.name)}",
            f"# Label the report titles use: {conditions}.",
            f"condition = {_str(spec.condition)}",
        ]
    return [
        f"# {FILL_IN}: one line saying what {name} is, for `twoterm workcells` (a label, not part of an arm's identity).",
        f"# (The source's: {_str(spec.description or spec.name)}.)",
        f"description = {_str(f'{FILL_IN}: what {name} is, in one line')}",
        f"# {FILL_IN}: the condition the report files it under and titles it by: {conditions};",
        f"# {CUSTOM_CONDITION} (as written) claims no paper table. (The source's: {_str(spec.condition)}.)",
        f"condition = {_str(CUSTOM_CONDITION)}",
    ]


def _libero_head(spec: WorkcellSpec, name: str | None, fill_in: bool) -> list[str]:
    # A LIBERO workcell: its payload, pick and place come from the task, so [libero] replaces [task] and payload.
    lib = spec.libero
    return [
        f"# A twoterm workcell on a LIBERO scene, written from {spec.source or spec.name} by `twoterm workcells init`.",
        "# Lengths in millimetres, angles in degrees, in the task frame: LIBERO's workspace origin on the",
        "# surface the task's objects stand on (the table top, or the floor in LIBERO-Object), x away from the robot.",
        "# Field reference: docs/workcells.md (LIBERO workcells). `twoterm workcells show FILE` checks it.",
        "",
        f"name = {_str(name or spec.name)}",
        *_labels(spec, name or spec.name, fill_in),
        "# The task instruction handed to the policy (default: the LIBERO task's own language).",
        f"instruction = {_str(spec.instruction)}",
        f"policy = {_str(spec.policy)}",
        f"# Episode length cap, control steps at 20 Hz (1-{LIMITS['max_steps']}).",
        f"max_steps = {spec.max_steps}",
        "",
        "[libero]",
        "# The suite, the task (its name, or its index in LIBERO's default order) and the init state every episode starts",
        "# from: an index, or \"per_seed\" (seed s starts from init state s mod N; the modules stay where init state 0 puts them).",
        f"suite = {_str(lib.suite)}",
        f"task = {_str(lib.task)}",
        f"init_state = {_str(lib.init_state) if isinstance(lib.init_state, str) else lib.init_state}",
        "# Distractors the modules replace (taken out of the scene), by their LIBERO object names.",
        "replaces = [" + ", ".join(_str(r) for r in lib.replaces) + "]",
    ]


def template(spec: WorkcellSpec, name: str | None = None, fill_in: bool = False) -> str:
    """Return ``spec`` as a commented TOML workcell file (named ``name`` if given).

    With ``fill_in`` the description and condition are left for the user
    (marked FILL IN), not copied from ``spec``.
    """
    hx, hy = (h * 1000 for h in BENCH_HALF_M)
    mm = lambda v: v * 1000  # noqa: E731
    lines = [
        f"# A twoterm workcell, written from {spec.source or spec.name} by `twoterm workcells init`.",
        "# Lengths in millimetres, angles in degrees, in the bench frame: origin at the centre of",
        f"# the bench top (world height 0.80 m), x away from the robot (bench x within +-{hx:g}),",
        f"# y to the robot's left (within +-{hy:g}), z up; the robot's base stands at x = -560, y = 0.",
        "# Field reference: docs/workcells.md. `twoterm workcells show FILE` checks it.",
        "",
        "# The workcell's name: tables, figure panels, file names and `report --workcell` use it.",
        f"name = {_str(name or spec.name)}",
        *_labels(spec, name or spec.name, fill_in),
        "# The task instruction handed to the policy.",
        f"instruction = {_str(spec.instruction)}",
        f"# The carried object: {', '.join(PAYLOADS)}.",
        f"payload = {_str(spec.payload)}",
        "# The workcell's own policy (--policy overrides): scripted, scripted_arc, openvla:PATH.",
        f"policy = {_str(spec.policy)}",
        f"# Episode length cap, control steps at 20 Hz (1-{LIMITS['max_steps']}).",
        f"max_steps = {spec.max_steps}",
        "",
        "[task]",
        f"# Where the payload starts: on the bench, within {REACH_M * 1000:g} mm of the robot's base.",
        f"pick_mm = {_vec(map(mm, spec.pick_m))}",
        "# Centre of the place target (as pick). The route is the straight line from pick to place.",
        f"place_mm = {_vec(map(mm, spec.place_m))}",
        f"# Success: payload centre within this radius of the place target, resting, released ((0, {LIMITS['place_radius_mm']:g}].",
        f"place_radius_mm = {_num(mm(spec.place_radius_m))}",
        f"# Uniform jitter of the start per episode ([0, {LIMITS['pick_jitter_mm']:g}]).",
        f"pick_jitter_mm = {_num(mm(spec.pick_jitter_m))}",
    ]
    if spec.libero is not None:
        lines = _libero_head(spec, name, fill_in)
    for m in spec.modules:
        lines += [
            "",
            "[[module]]  # one table per battery module",
            "# Module centre; both busbars must lie on the bench.",
            f"center_mm = {_vec(map(mm, m.center_m))}",
            "# Terminal axis angle, counter-clockwise seen from above, from the bench's +x axis ([-360, 360]).",
            f"yaw_deg = {_num(m.yaw_deg)}",
            f"# Gap between the two busbars' facing surfaces, the paper's 2s ((0, {LIMITS['separation_mm']:g}]).",
            f"separation_mm = {_num(mm(m.separation_m))}",
            f"# Busbar size: along the terminal axis, across it, height (each in (0, {LIMITS['busbar_mm']:g}]).",
            f"busbar_mm = {_vec(map(mm, m.busbar_m))}",
            f"# Busbar tops above the bench (above the busbar's own height, at most {LIMITS['height_mm']:g});",
            "# the scripted policy carries the payload's bottom 175-265 mm above the bench.",
            f"height_mm = {_num(mm(m.height_m))}",
        ]
    lay = spec.layout
    lim = LIMITS["layout_mm"]
    lines += ["", "# Per-episode offsets of every module's pose, drawn from the episode seed (held-out layout)."]
    if lay is None:
        lines += ["# Uncomment to sample the layout per episode:", "# [layout]",
                  f"# x_mm = [-60, 60]  # within +-{lim:g}", "# y_mm = [-60, 60]", "# yaw_deg = [-45, 45]  # within +-180"]
    else:
        lines += ["[layout]", f"x_mm = {_vec(map(mm, lay.x_m))}  # within +-{lim:g}", f"y_mm = {_vec(map(mm, lay.y_m))}",
                  f"yaw_deg = {_vec(lay.yaw_deg)}  # within +-180"]
    return "\n".join(lines) + "\n"
