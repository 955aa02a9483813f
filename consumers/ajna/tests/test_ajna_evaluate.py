"""Evaluation metrics: sparsification/AUSE against the oracle (curves written out by hand), precision/recall,
and the dataset loop with a predictor that returns zero flow, whose EPE must equal the trivial row's."""

import numpy as np
import pytest
import torch

from ajna.evaluate import (
    FRACTIONS,
    area_between,
    ause,
    curves,
    evaluate_dataset,
    metrics,
    precision_recall,
    sparsification,
)
from ajna.uncertainty import make_loss


def test_ause_is_zero_for_the_oracle_and_positive_otherwise():
    rng = np.random.default_rng(0)
    err = rng.exponential(1.0, 5000)
    assert ause(err, err) == (0.0, 0.0)
    area, rel = ause(rng.random(5000), err)
    assert area > 0.2 and 0 < rel < 1
    curve = sparsification(err, err)
    assert curve[0] == pytest.approx(err.mean()) and np.all(np.diff(curve) <= 1e-12)  # removing worst first


def test_sparsification_by_hand():
    """Four pixels, errors 4 3 2 1, ranked backwards (the smallest error looks the most uncertain)."""
    err, score, fractions = (
        np.array([4.0, 3.0, 2.0, 1.0]),
        np.array([1.0, 2.0, 3.0, 4.0]),
        np.array([0, 0.25, 0.5, 0.75]),
    )
    curve, oracle = curves(score, err, fractions)
    assert curve.tolist() == [2.5, 3.0, 3.5, 4.0]  # removing 1, then 2, then 3
    assert oracle.tolist() == [2.5, 2.0, 1.5, 1.0]  # removing 4, then 3, then 2
    # differences 0 1 2 3 at steps of 1/4: trapezoids (0+1)/2 + (1+2)/2 + (2+3)/2, times 1/4
    assert area_between(curve, oracle, fractions) == (pytest.approx(1.125), pytest.approx(1.125 / 2.5))
    # at the default fractions, 50 pixels remove one per step (0.58 * 50 = 28.999... still removes 29)
    err = np.arange(50.0, 0.0, -1.0)
    assert sparsification(err, err).tolist() == [(1 + 50 - k) / 2 for k in range(50)]  # left: 1 .. 50 - k
    assert sparsification(-err, err).tolist() == [(k + 1 + 50) / 2 for k in range(50)]  # left: k + 1 .. 50


def test_metrics_record_the_curves():
    rng = np.random.default_rng(1)
    epe, valid = rng.exponential(1.0, 3000), rng.random(3000) > 0.1
    score = epe + rng.normal(0, 1.0, 3000)
    m = metrics(epe, np.ones(3000), valid, rng.random(3000) > 0.5, score)
    assert m["sparsification"] == sparsification(score[valid], epe[valid]).tolist()
    assert m["oracle"] == sparsification(epe[valid], epe[valid]).tolist()
    assert len(m["sparsification"]) == len(FRACTIONS) and m["sparsification"][0] == pytest.approx(m["epe_noc"])
    assert (m["ause"], m["ause_rel"]) == area_between(np.array(m["sparsification"]), np.array(m["oracle"]))
    assert "sparsification" not in metrics(epe, np.ones(3000), valid, valid, None)


def test_precision_recall():
    score = np.array([0.9, 0.8, 0.7, 0.1, 0.05])
    target = np.array([True, True, False, False, True])
    pr = precision_recall(score, target)
    assert pr["ap"] == pytest.approx((1 + 1 + 3 / 5) / 3)
    assert (pr["precision"], pr["recall"], pr["threshold"]) == (1.0, pytest.approx(2 / 3), 0.8)
    m = metrics(
        np.array([0.0, 4.0, 10.0]),
        np.array([1.0, 1.0, 1000.0]),
        np.array([True, True, False]),
        np.array([False, True, True]),
        np.array([0.1, 2.0, 5.0]),
    )
    assert m["epe_noc"] == 2.0 and m["epe_occ"] == 10.0 and m["fl_all"] == pytest.approx(100 / 3)
    assert m["occ_ap"] == 1.0 and m["pearson"] == pytest.approx(1.0)


class ZeroFlow:
    """A predictor with no opinion: zero flow, constant Υ."""

    name = "zero"
    loss = make_loss("ajna")

    def __call__(self, x):
        n, _, h, w = x.shape
        ups = torch.zeros(n, 2, h, w)
        return torch.zeros(n, 2, h, w), ups, self.loss.std(ups)


def test_evaluate_dataset_rows(pile):
    res = evaluate_dataset(pile, ZeroFlow(), baselines=True)
    rows = res["methods"]
    assert set(rows) == {"zero", "dis_medium", "farneback", "zero_flow"}
    for k in ("epe_all", "epe_noc", "epe_occ", "fl_all"):
        assert rows["zero"][k] == pytest.approx(rows["zero_flow"][k])
    assert rows["zero_flow"]["epe_all"] > 0.5  # the tiny orbit moves
    assert rows["dis_medium"]["epe_noc"] < rows["zero_flow"]["epe_noc"]
    assert res["fractions"] == FRACTIONS.tolist() and "sparsification" not in rows["zero_flow"]
    for name in ("zero", "dis_medium", "farneback"):  # every method with a score: its curve and its oracle
        curve, oracle = np.array(rows[name]["sparsification"]), np.array(rows[name]["oracle"])
        assert curve[0] == pytest.approx(rows[name]["epe_noc"]) == pytest.approx(oracle[0])
        assert np.all(np.diff(oracle) <= 1e-9) and np.all(oracle <= curve + 1e-9)
        assert rows[name]["ause"] == area_between(curve, oracle)[0]
