"""``ajna eval``: flow accuracy and uncertainty quality of Ajna and the OpenCV baselines on a dataset.

Pixels (pooled over every pair of the dataset; "surface" = a pixel whose reprojected flow is defined,
:mod:`ajna.data`):

- ``epe_all`` / ``epe_noc`` / ``epe_occ``: mean end-point error (pixels) on surface pixels against the
  reprojected flow / on ``flow_fw_valid`` pixels against ``flow_fw`` / on surface pixels that are not
  valid (occluded at f+1 or leaving the image) against the reprojected flow;
- ``fl_all``: % of surface pixels whose EPE exceeds both 3 px and 5 % of the true flow's length (KITTI);
- ``pearson``: correlation of the uncertainty score with the EPE on valid pixels (eq. 2.4 asks for > 0);
- ``ause`` / ``ause_rel``: area between the sparsification curve (mean EPE of the valid pixels left after
  removing the most uncertain fraction, at :data:`FRACTIONS` 0, 0.02, ..., 0.98) and the oracle's (removing the
  largest errors first), in pixels / divided by the EPE at fraction 0 (Ilg et al. 2018); both curves are kept
  as ``sparsification`` and ``oracle`` (lists, px) and the fractions as the results' ``fractions``, so that
  :mod:`ajna.plot` can draw them from the saved JSON;
- ``occ_ap``, ``occ_precision``, ``occ_recall``: average precision of the score as a detector of occluded
  surface pixels (``flow_fw_valid`` false), and precision/recall at the threshold of best F1 (reported as
  ``occ_threshold``, in the score's units); ``bnd_*`` the same for ``boundary`` pixels.

The score is Ajna's vector standard deviation (σ_u² + σ_v²)^½ in pixels; for DIS and Farnebäck the
forward-backward inconsistency (:mod:`ajna.baselines`).
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch.utils.data import DataLoader, Subset

from .baselines import BASELINES, run_baseline
from .data import AjnaPairs

FRACTIONS = np.arange(0.0, 1.0, 0.02)


def sparsification(score: np.ndarray, err: np.ndarray, fractions: np.ndarray = FRACTIONS) -> np.ndarray:
    """Mean ``err`` of what is left after removing the ``fraction`` of highest ``score`` (ties by order)."""
    order = np.argsort(-score, kind="stable")
    # tail[k] = sum of errors from rank k on, in float64 (a float32 sum over 700k pixels drifts by 5e-5 relative)
    tail = np.cumsum(err[order][::-1], dtype=np.float64)[::-1]
    n = len(err)
    # floor(fraction * n) removed; the 1e-9 keeps 0.58 * 50 = 28.999... at 29
    ks = np.minimum(np.floor(np.asarray(fractions) * n + 1e-9).astype(np.int64), n - 1)
    return tail[ks] / (n - ks)


def curves(score: np.ndarray, err: np.ndarray, fractions: np.ndarray = FRACTIONS) -> tuple[np.ndarray, np.ndarray]:
    """The sparsification curve of ``score`` and the oracle's (the errors ranking themselves)."""
    return sparsification(score, err, fractions), sparsification(err, err, fractions)


def area_between(curve: np.ndarray, oracle: np.ndarray, fractions: np.ndarray = FRACTIONS) -> tuple[float, float]:
    """AUSE (trapezoidal area between the curves, px) and AUSE relative to the curve's start (the mean error)."""
    area = float(np.trapz(np.asarray(curve) - np.asarray(oracle), fractions))
    return area, area / max(float(curve[0]), 1e-12)


def ause(score: np.ndarray, err: np.ndarray) -> tuple[float, float]:
    """:func:`area_between` of ``score``'s curve and the oracle's at :data:`FRACTIONS`."""
    return area_between(*curves(score, err))


def precision_recall(score: np.ndarray, target: np.ndarray) -> dict[str, float]:
    """Average precision, and precision/recall/threshold at the best F1, of ``score`` detecting ``target``."""
    positives = int(target.sum())
    if positives == 0 or positives == len(target):
        return {"ap": float("nan"), "precision": float("nan"), "recall": float("nan"), "threshold": float("nan")}
    order = np.argsort(-score, kind="stable")
    s, t = score[order], target[order]
    last = np.r_[s[1:] != s[:-1], True]  # end of each run of equal scores
    tp = np.cumsum(t)[last].astype(np.float64)
    fp = np.cumsum(~t)[last].astype(np.float64)
    precision, recall = tp / (tp + fp), tp / positives
    ap = float(np.sum(np.diff(np.r_[0.0, recall]) * precision))
    f1 = 2 * precision * recall / np.maximum(precision + recall, 1e-12)
    k = int(np.argmax(f1))
    return {"ap": ap, "precision": float(precision[k]), "recall": float(recall[k]), "threshold": float(s[last][k])}


def metrics(
    epe: np.ndarray, gt_mag: np.ndarray, valid: np.ndarray, boundary: np.ndarray, score: np.ndarray | None
) -> dict:
    """The module docstring's metrics from pooled surface pixels (1-D arrays of equal length)."""
    occ = ~valid
    out = {
        "epe_all": float(epe.mean()),
        "epe_noc": float(epe[valid].mean()),
        "epe_occ": float(epe[occ].mean()) if occ.any() else float("nan"),
        "fl_all": 100.0 * float(((epe > 3.0) & (epe > 0.05 * gt_mag)).mean()),
        "pixels": int(len(epe)),
        "occluded_pixels": int(occ.sum()),
    }
    if score is not None:
        out["pearson"] = float(np.corrcoef(score[valid], epe[valid])[0, 1])
        curve, oracle = curves(score[valid], epe[valid])
        out["ause"], out["ause_rel"] = area_between(curve, oracle)
        out["sparsification"], out["oracle"] = curve.tolist(), oracle.tolist()
        for key, target in (("occ", occ), ("bnd", boundary)):
            out |= {f"{key}_{k}": v for k, v in precision_recall(score, target).items()}
    return out


def evaluate_dataset(
    root, predictor, baselines: bool = True, max_pairs: int | None = None, batch_size: int = 4
) -> dict:
    """Metrics of ``predictor`` (an :class:`ajna.predict.Predictor`) and the baselines on every pair."""
    ds = AjnaPairs(root, full=True)
    if max_pairs:
        ds = Subset(ds, list(range(min(max_pairs, len(ds)))))
    names = [predictor.name] + (list(BASELINES) if baselines else [])
    pooled = {n: {"epe": [], "score": []} for n in names}
    common = {"gt_mag": [], "valid": [], "boundary": []}
    seconds = dict.fromkeys(names, 0.0)
    for batch in DataLoader(ds, batch_size=batch_size):
        surface = batch["full_valid"]
        gt = torch.where(batch["valid"][:, None], batch["flow"], batch["flow_full"])
        common["gt_mag"].append(gt.norm(dim=1)[surface].numpy())
        common["valid"].append(batch["valid"][surface].numpy())
        common["boundary"].append(batch["boundary"][surface].numpy())
        t0 = time.perf_counter()
        flow, _, std = predictor(batch["input"])
        seconds[predictor.name] += time.perf_counter() - t0
        outputs = {predictor.name: (flow, std.norm(dim=1))}
        for name in names[1:]:
            t0 = time.perf_counter()
            runs = [run_baseline(name, x) for x in batch["input"]]
            seconds[name] += time.perf_counter() - t0
            outputs[name] = (torch.stack([r[0] for r in runs]), torch.cat([r[1] for r in runs]))
        for name, (f, score) in outputs.items():
            pooled[name]["epe"].append((f - gt).norm(dim=1)[surface].numpy())
            pooled[name]["score"].append(score[surface].numpy())
    cat = {k: np.concatenate(v) for k, v in common.items()}
    results = {"data": str(root), "pairs": len(ds), "fractions": FRACTIONS.tolist(), "methods": {}}
    for name in names:
        m = metrics(
            np.concatenate(pooled[name]["epe"]),
            cat["gt_mag"],
            cat["valid"],
            cat["boundary"],
            np.concatenate(pooled[name]["score"]),
        )
        m["ms_per_pair"] = 1000.0 * seconds[name] / len(ds)
        results["methods"][name] = m
    zero = metrics(cat["gt_mag"], cat["gt_mag"], cat["valid"], cat["boundary"], None)
    results["methods"]["zero_flow"] = zero  # the trivial predictor, for scale
    return results


COLUMNS = [
    ("epe_all", "EPE all"),
    ("epe_noc", "EPE noc"),
    ("epe_occ", "EPE occ"),
    ("fl_all", "Fl-all %"),
    ("pearson", "rho(U,EPE)"),
    ("ause", "AUSE px"),
    ("ause_rel", "AUSE rel"),
    ("occ_ap", "occ AP"),
    ("occ_precision", "occ P"),
    ("occ_recall", "occ R"),
    ("bnd_ap", "bnd AP"),
    ("bnd_precision", "bnd P"),
    ("bnd_recall", "bnd R"),
    ("ms_per_pair", "ms/pair"),
]


def format_table(results: dict) -> str:
    any_m = next(iter(results["methods"].values()))
    lines = [
        f"{results['data']}: {results['pairs']} pairs, {any_m['pixels']} surface pixels "
        f"({any_m['occluded_pixels']} occluded or leaving the view)",
        f"{'method':<18}" + "".join(f"{label:>11}" for _, label in COLUMNS),
    ]
    for name, m in results["methods"].items():
        cells = "".join(f"{m[k]:>11.3f}" if isinstance(m.get(k), float) else f"{'-':>11}" for k, _ in COLUMNS)
        lines.append(f"{name:<18}{cells}")
    return "\n".join(lines)
