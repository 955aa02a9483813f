"""``nudgeseg eval``: seeded episodes per sequence, scored per method next to Table 3.2 and 3.3.

NudgeSeg and the one-nudge baseline are scored on their final hypothesis against the final frame's
ground truth; the passive baseline on its best frame of the NudgeSeg episode (thesis 3.3.2.3). Every
visible object is one trial (a glued compound is one object).
"""

from __future__ import annotations

import numpy as np

from worldgen.interactive import THESIS_NAMES, PileEnv

from .baselines import one_nudge, passive
from .episode import Params, run_episode
from .flow import flow_source
from .metrics import object_ious, summarise
from .refine import labels

# Table 3.2 (NudgeSeg, 0-MMS, PointRend colour, Mask-RCNN colour): IoU, DR50, DR75, IoU_s
THESIS_TABLE_3_2 = {
    "grassmoss": {
        "nudgeseg": (0.82, 89.6, 86.3, 0.88),
        "one_nudge": (0.77, 64.3, 64.4, 0.84),
        "passive": (0.14, 11.1, 10.1, 0.83),
    },
    "rocks": {
        "nudgeseg": (0.87, 94.1, 91.1, 0.89),
        "one_nudge": (0.63, 30.2, 30.9, 0.80),
        "passive": (0.16, 14.7, 13.5, 0.97),
    },
    "ycb": {
        "nudgeseg": (0.68, 80.9, 74.5, 0.77),
        "one_nudge": (0.58, 28.4, 42.3, 0.70),
        "passive": (0.44, 42.4, 38.8, 0.96),
    },
    "ycb_attached": {
        "nudgeseg": (0.70, 82.0, 76.2, 0.75),
        "one_nudge": (0.61, 32.2, 32.4, 0.72),
        "passive": (0.38, 37.7, 33.1, 0.79),
    },
}
# Table 3.3 (GrassMoss, NudgeSeg): (eps_m %, eps_a deg) -> IoU, DR50, DR75
THESIS_TABLE_3_3 = {
    (0, 0): (0.82, 89, 86),
    (5, 0): (0.77, 82, 77),
    (10, 0): (0.70, 74, 69),
    (20, 0): (0.64, 68, 60),
    (0, 10): (0.62, 61, 46),
    (0, 20): (0.41, 60, 37),
    (0, 30): (0.23, 49, 17),
}
METHODS = ("nudgeseg", "one_nudge", "passive")


def evaluate(
    sequence: str,
    episodes: int,
    methods=METHODS,
    seed: int = 0,
    eps_m: float = 0.0,
    eps_a: float = 0.0,
    flow: str = "gt",
    resolution=(160, 120),
    params: Params = Params(),
    monochrome: bool = True,
    keep=None,
    log=None,
    render: dict | None = None,
) -> dict:
    """{method: Scores.row()} over ``episodes`` seeded episodes (seeds seed .. seed + episodes - 1).

    ``keep(method, seed, episode, env)`` is called with every episode while ``env`` still holds it (to
    record it), ``log(method, seed,
    ious, nudges)`` with every episode's scores (so that a long evaluation reports as it goes).
    """
    unknown = set(methods) - set(METHODS)
    if unknown:
        raise ValueError(f"methods: unknown {sorted(unknown)} (expected some of {', '.join(METHODS)})")
    if episodes < 1:
        raise ValueError(f"episodes: must be >= 1, got {episodes}")
    env = PileEnv(sequence, resolution=resolution, monochrome=monochrome, **(render or {}))
    ious = {m: [] for m in methods}
    nudges = {m: [] for m in methods}
    done = {m: 0 for m in methods}
    try:
        for s in range(seed, seed + episodes):
            src = flow_source(flow, eps_m, eps_a, seed=s)
            ep = None
            if "nudgeseg" in methods or "passive" in methods:
                ep = run_episode(env, src, s, params)
                if keep:
                    keep("nudgeseg", s, ep, env)
            if "nudgeseg" in methods:
                pred = labels(ep.hypotheses, ep.info["instance"].shape)
                ious["nudgeseg"] += object_ious(pred, ep.info["instance"], ep.info["objects"])
                nudges["nudgeseg"].append(ep.nudges)
            if "passive" in methods:
                best = max(
                    (object_ious(passive(st.obs), st.instance, ep.info["objects"]) for st in ep.steps),
                    key=lambda v: float(np.mean(v)) if v else -1.0,
                )
                ious["passive"] += best
                nudges["passive"].append(0)
            if "one_nudge" in methods:
                one = one_nudge(env, flow_source(flow, eps_m, eps_a, seed=s), s, params)
                if keep:
                    keep("one_nudge", s, one, env)
                pred = labels(one.hypotheses, one.info["instance"].shape)
                ious["one_nudge"] += object_ious(pred, one.info["instance"], one.info["objects"])
                nudges["one_nudge"].append(1)
            if log:
                for m in methods:
                    log(m, s, ious[m][done[m] :], nudges[m][-1])
                    done[m] = len(ious[m])
    finally:
        env.close()
    return {m: summarise(ious[m], nudges[m]).row() for m in methods}


def table(sequence: str, results: dict) -> str:
    """Markdown rows: measured next to the thesis's Table 3.2."""
    ref = THESIS_TABLE_3_2.get(sequence, {})
    lines = [
        f"| {THESIS_NAMES.get(sequence, sequence)} | method | IoU | DR50 % | DR75 % | IoU_s | nudges | objects "
        f"| thesis IoU / DR50 / DR75 / IoU_s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for m, r in results.items():
        t = ref.get(m)
        lines.append(
            f"| | {m} | {r['IoU']:.2f} | {r['DR50']:.1f} | {r['DR75']:.1f} | {r['IoU_s']:.2f} | "
            f"{r['nudges']:.1f} | {r['objects']} | {' / '.join(map(str, t)) if t else ''} |"
        )
    return "\n".join(lines)
