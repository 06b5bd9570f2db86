"""Measure the forecast gain table (metres per unit command per control step) on a workcell.

    python benchmarks/calibrate_gain.py [frontier_bench] [--seed 5]

Prints the (2, 3) table (rows: positive, negative commands; columns x, y, z)
measured by :func:`twoterm_cli.workcells.calibration.measure_forecast_gain`,
beside the constants the filter uses (``twoterm_cli.control.FORECAST_GAIN_M``).
"""

from __future__ import annotations

import argparse

import numpy as np

from twoterm_cli.control import FORECAST_GAIN_M
from twoterm_cli.policies.registry import make_policy
from twoterm_cli.workcells.calibration import measure_forecast_gain
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.spec import load


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("workcell", nargs="?", default="frontier_bench")
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()
    spec = load(args.workcell)
    wc = Workcell(spec)
    table = measure_forecast_gain(wc, make_policy(spec.policy), args.seed)
    np.set_printoptions(precision=5, suppress=True)
    print(f"measured on {spec.name}, seed {args.seed} (mm per unit command per step):")
    for row, name in ((0, "+"), (1, "-")):
        print(f"  {name}x {table[row, 0] * 1000:6.2f}  {name}y {table[row, 1] * 1000:6.2f}  {name}z {table[row, 2] * 1000:6.2f}")
    print("constants (twoterm_cli.control.FORECAST_GAIN_M):")
    for row, name in ((0, "+"), (1, "-")):
        g = FORECAST_GAIN_M[row]
        print(f"  {name}x {g[0] * 1000:6.2f}  {name}y {g[1] * 1000:6.2f}  {name}z {g[2] * 1000:6.2f}")
    print(f"largest relative difference: {np.abs(table / FORECAST_GAIN_M - 1).max():.3f}")


if __name__ == "__main__":
    main()
