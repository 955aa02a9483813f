"""flybench: simulated seconds per wall second of the closed loop, and where the wall time goes.

    python bench/bench_flybench.py      # 320x240, 3 rounds x (forest gt/depth, dodge gt/dodge, gap gt/gap,
                                        #                     street gt/drive)
    python bench/bench_flybench.py --resolution 160x120 --rounds 5 [--tasks forest street]

One process; the tasks' episodes are interleaved round by round (so a busy host affects all
alike) and medians over rounds are printed. Per task: the loop's simulated seconds per wall second
(1.0 = real time; the ratio to real time is what the column means) and the share of wall time in the
exact collision query, the forest's ideal safe point (scoring, not part of the robot's loop), ray-cast
rendering, perception, the policy, MAVLink (Pilot tick -> UDP ->
the simulated vehicle has parsed the override) and the vehicle dynamics; "other" is the loop itself
and each episode's set-up (scene generation, the vehicle's socket, the link's connection, arming). Simulated
seconds include the take-off.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

from flybench.runner import fly_episode
from worldgen.spec import load_spec

STREET_TIMEOUT = 50.0
SPECS = Path(__file__).resolve().parents[1] / "scenespecs"
PARTS = ("clearance", "truth", "render", "perception", "policy", "mavlink", "dynamics")
CASES = {"forest": "depth", "dodge": "dodge", "gap": "gap", "street": "drive"}  # task (= spec) -> policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--tasks", nargs="+", choices=list(CASES), default=list(CASES))
    args = ap.parse_args()
    torch.set_num_threads(1)  # as `flybench run`
    w, h = (int(x) for x in args.resolution.split("x"))
    cases = {task: CASES[task] for task in args.tasks}
    specs = {
        task: load_spec(SPECS / f"{task}.toml", [f"camera.resolution=[{w},{h}]", "dataset.scenes=64"]) for task in cases
    }
    results = {task: [] for task in cases}
    for r in range(args.rounds):
        for task, policy in cases.items():
            t0 = time.perf_counter()
            # the street's timeout: its 20 m at the car's 0.8 m/s, and the way round parked cars (README)
            _, ep = fly_episode(
                specs[task], r, "gt", policy, **({"timeout": STREET_TIMEOUT} if task == "street" else {})
            )
            wall = time.perf_counter() - t0
            shares = {k: ep.timings[k] / wall for k in PARTS}
            flown = ep.trajectory[-1, 0] - ep.trajectory[0, 0]  # simulated seconds, the take-off included
            results[task].append((flown / wall, shares, ep.outcome, ep.trajectory[-1, 0]))
    print(f"closed loop at {w}x{h}, {args.rounds} rounds (medians; shared machine)")
    print(f"{'task':7} {'sim s/wall s':>12} " + " ".join(f"{k:>10}" for k in (*PARTS, "other")))
    for task, rows in results.items():
        rate = statistics.median(r[0] for r in rows)
        med = {k: statistics.median(r[1][k] for r in rows) for k in PARTS}
        other = 1 - sum(med.values())
        print(f"{task:7} {rate:12.2f} " + " ".join(f"{100 * v:9.1f}%" for v in (*med.values(), other)))
        print("        episodes: " + ", ".join(f"{o} at {t:.2f} s" for _, _, o, t in rows))


if __name__ == "__main__":
    main()
