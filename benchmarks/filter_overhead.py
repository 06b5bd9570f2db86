"""Cost of one filter decision, excluding the distance queries themselves.

Runs each main predicate with each fallback against a synthetic geometry
provider whose queries cost almost nothing (precomputed clearances, looked
up by a cheap affine model), on states where the command is admitted and on
states where it is rejected, and prints the median microseconds per decision.

    python benchmarks/filter_overhead.py [--decisions 2000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from twoterm_cli.filter import Composite, Conjunctive, RuntimeFilter, TwoSite, barrier_projection, hold, retreat, sampled_search


class AffineGeometry:
    """Clearances affine in the payload offset: d(o) = d0 + o . n (one multiply-add; ~free)."""

    n_modules = 1

    def __init__(self, d0: np.ndarray, normals: np.ndarray):
        self.d0 = d0  # (2,)
        self.normals = normals  # (2, 3)
        self.calls = 0
        self.query_s = 0.0

    def terminal_clearances(self, offsets: np.ndarray) -> np.ndarray:
        t = time.perf_counter()
        out = (self.d0[None, :] + offsets @ self.normals.T)[:, None, :]
        self.query_s += time.perf_counter() - t
        self.calls += 1
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=2000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n1 = np.array([1.0, 0.0, 0.3]) / np.linalg.norm([1.0, 0.0, 0.3])
    n2 = np.array([-1.0, 0.0, 0.3]) / np.linalg.norm([-1.0, 0.0, 0.3])
    predicates = {"conjunctive 20mm": Conjunctive(0.02), "two-site 10mm": TwoSite(0.01), "composite 20/5mm": Composite(0.02, 0.005)}
    fallbacks = {"hold": hold(), "retreat": retreat(), "search": sampled_search(), "barrier": barrier_projection(0.5)}
    print(f"{'predicate':<18} {'fallback':<8} {'admitted us':>12} {'rejected us':>12} {'queries/rej':>12} {'mean@2% us':>11}")
    for pname, pred in predicates.items():
        for fname, fb in fallbacks.items():
            f = RuntimeFilter(pred, fb)
            res = {}
            for case, d0 in (("admitted", np.array([0.2, 0.2])), ("rejected", np.array([0.012, 0.015]))):
                geo = AffineGeometry(d0, np.vstack([n1, n2]))
                times, queries = [], []
                for _ in range(args.decisions):
                    a = np.concatenate([rng.uniform(-1, 1, 3) * [0.2, 0.2, 1.0] - [0, 0, 0.5], np.zeros(3), [1.0]])
                    geo.query_s = 0.0
                    t0 = time.perf_counter()
                    _, dec = f.step(a, geo)
                    times.append(time.perf_counter() - t0 - geo.query_s)
                    queries.append(dec.queries)
                res[case] = (np.median(times) * 1e6, np.median(queries))
            # The paper's retreat arms reject about 2% of commands.
            mean = 0.98 * res["admitted"][0] + 0.02 * res["rejected"][0]
            print(f"{pname:<18} {fname:<8} {res['admitted'][0]:>12.1f} {res['rejected'][0]:>12.1f} {res['rejected'][1]:>12.0f} {mean:>11.1f}")
    print("target: <= 100 us per decision (under 1% of a ~15 ms simulated control step)")


if __name__ == "__main__":
    main()
