"""A process for the race tests: gets ready, waits for a go file, then does one thing at the same moment as its twins.

    _racer.py create DB GO         open (create) the store
    _racer.py record DB GO N STEPS  store seeds 0..N-1 of one arm, printing "SEED 1" if it stored it, "SEED 0" if skipped
"""

import os
import sys
import time

from twoterm_cli.arms import ArmConfig
from twoterm_cli.store import open_store

from _synthetic import synthetic_record

mode, db, go = sys.argv[1], sys.argv[2], sys.argv[3]
store = open_store(db) if mode == "record" else None
print("ready", flush=True)
while not os.path.exists(go):
    time.sleep(0.0005)
if mode == "create":
    open_store(db)
    print("ok", flush=True)
else:
    n, steps = int(sys.argv[4]), int(sys.argv[5])
    run = store.start_run("racer", sys.argv)
    arm = store.arm_id(ArmConfig(workcell="race_bench", policy="scripted"))
    for seed in range(n):
        print(seed, int(store.record(run, arm, synthetic_record(seed, steps=steps, modules=2))), flush=True)
    store.finish_run(run)
