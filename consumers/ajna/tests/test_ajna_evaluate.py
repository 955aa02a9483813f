"""Evaluation metrics: sparsification/AUSE against the oracle, precision/recall, and the dataset loop with a
predictor that returns zero flow, whose EPE must equal the trivial row's."""

import numpy as np
import pytest
import torch

from ajna.evaluate import ause, evaluate_dataset, metrics, precision_recall, sparsification
from ajna.uncertainty import make_loss


def test_ause_is_zero_for_the_oracle_and_positive_otherwise():
    rng = np.random.default_rng(0)
    err = rng.exponential(1.0, 5000)
    assert ause(err, err) == (0.0, 0.0)
    area, rel = ause(rng.random(5000), err)
    assert area > 0.2 and 0 < rel < 1
    curve = sparsification(err, err)
    assert curve[0] == pytest.approx(err.mean()) and np.all(np.diff(curve) <= 1e-12)  # removing worst first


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
