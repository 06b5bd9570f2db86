"""A writer process for the store tests: records seeds of one arm, announcing each first."""

import sys

from twoterm_cli.arms import ArmConfig
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

db, workcell, n, steps = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
store = open_store(db)
run = store.start_run("test-writer", sys.argv)
arm = store.arm_id(ArmConfig(workcell=workcell, policy="synthetic"))
done = store.done_seeds(arm)
for seed in range(n):
    if seed in done:
        continue
    print(f"begin {seed}", flush=True)
    store.record(run, arm, synthetic_record(seed, steps=steps, modules=2))
store.finish_run(run)
print("done", flush=True)
