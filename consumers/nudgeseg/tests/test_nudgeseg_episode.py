"""A whole seeded episode in the interactive pile, the flow noise, the records and the command."""

import json

import numpy as np
import pytest

from nudgeseg.cli import main
from nudgeseg.episode import run_episode
from nudgeseg.flow import GroundTruthFlow, flow_source, noisy_flow
from nudgeseg.metrics import object_ious, summarise
from nudgeseg.record import read_episode, write_episode
from nudgeseg.refine import labels
from worldgen.interactive import PileEnv


@pytest.fixture(scope="module")
def episode():
    env = PileEnv("rocks", count=(3, 3))
    ep = run_episode(env, GroundTruthFlow(), seed=0)
    env.close()
    return ep


def test_ground_truth_episode_segments_a_three_object_pile(episode):
    assert len(episode.info["objects"]) == 3
    pred = labels(episode.hypotheses, episode.info["instance"].shape)
    ious = object_ious(pred, episode.info["instance"], episode.info["objects"])
    s = summarise(ious, [episode.nudges])
    assert s.objects == 3 and s.dr50 == 100.0, ious
    assert 1 <= episode.nudges <= 20
    assert [st.reason for st in episode.steps[:3]] == ["reset", "active", "first"]


@pytest.mark.slow
def test_episode_is_seeded(episode):
    env = PileEnv("rocks", count=(3, 3))
    again = run_episode(env, GroundTruthFlow(), seed=0)
    env.close()
    assert again.nudges == episode.nudges
    assert all((a.hypothesis == b.hypothesis).all() for a, b in zip(again.steps, episode.steps))


def test_metrics_need_overlap_and_dr75_never_exceeds_dr50():
    inst = np.zeros((20, 20), np.int32)
    inst[2:8, 2:8], inst[10:18, 10:18] = 2, 3
    pred = np.zeros_like(inst)
    pred[2:8, 2:8] = 5  # exact
    pred[10:14, 10:18] = 1  # half of object 3
    ious = object_ious(pred, inst, [2, 3])
    assert ious == [1.0, 0.5]
    s = summarise(ious)
    assert (s.dr50, s.dr75, s.iou_s) == (100.0, 50.0, 0.75) and s.dr75 <= s.dr50


def test_noise_within_table_3_3_bounds():
    rng = np.random.default_rng(0)
    flow = np.tile([3.0, 4.0], (50, 50, 1))
    out = noisy_flow(flow, 10, 20, rng)
    mag = np.hypot(out[..., 0], out[..., 1])
    ang = np.degrees(np.arctan2(out[..., 1], out[..., 0]) - np.arctan2(4, 3))
    assert mag.min() >= 4.5 - 1e-9 and mag.max() <= 5.5 + 1e-9 and mag.std() > 0.1
    assert np.abs(ang).max() <= 20 + 1e-9 and np.abs(ang).max() > 15
    assert (noisy_flow(flow, 0, 0, rng) == flow).all()
    with pytest.raises(ValueError, match="eps_m"):
        noisy_flow(flow, -1, 0, rng)
    with pytest.raises(ValueError, match="flow"):
        flow_source("magic")


def test_record_round_trip_and_tamper_detection(episode, tmp_path):
    path = write_episode(episode, tmp_path, 0, {"sequence": "rocks"})
    doc, arrays = read_episode(path)
    assert doc["nudges"] == episode.nudges and len(doc["steps"]) == len(episode.steps)
    assert (arrays["hypothesis"][-1] == episode.steps[-1].hypothesis).all()
    npz = tmp_path / doc["npz"]
    npz.write_bytes(npz.read_bytes()[:-10])
    with pytest.raises(ValueError, match="checksum"):
        read_episode(path)


@pytest.mark.slow
def test_actions_replay_the_episode(episode):
    env = PileEnv("rocks", count=(3, 3))
    env.reset(seed=0)
    for st in episode.steps[1:]:
        obs = env.step(st.action)[0]
    env.close()
    assert (obs == episode.steps[-1].obs).all()


def test_cli_run_writes_episode_and_sheet(tmp_path, capsys):
    assert main(["run", "rocks", "--seed", "1", "--out", str(tmp_path), "--max-nudges", "3",
                 "--resolution", "96,72"]) == 0
    assert "seed 1" in capsys.readouterr().out
    doc = json.loads((tmp_path / "episode_000001.json").read_text())
    assert doc["nudges"] <= 3 and (tmp_path / "sheet_000001.png").stat().st_size > 0
    assert main(["run", "rocks", "--out", str(tmp_path), "--max-nudges", "0"]) == 1
    assert "--max-nudges" in capsys.readouterr().err


def test_ajna_flow_source_runs_on_the_observations():
    pytest.importorskip("ajna.predict")
    env = PileEnv("rocks", count=(3, 3), resolution=(96, 72), monochrome=True)
    a, _ = env.reset(seed=0)
    b, _, _, _, info = env.step({"kind": "move", "move": (0.05, 0, 0)})
    env.close()
    est = flow_source("ajna")(a, b, info)
    assert est.flow.shape == (72, 96, 2) and est.rho.shape == (72, 96)
    assert np.isfinite(est.flow).all() and (est.rho > 0).all()
    assert flow_source("auto").name == "ajna"
