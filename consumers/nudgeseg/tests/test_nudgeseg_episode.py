"""A whole seeded episode in the interactive pile, the flow noise, the records and the command."""

import json

import numpy as np
import pytest

from nudgeseg.cli import main
from nudgeseg.episode import run_episode
from nudgeseg.flow import GroundTruthFlow, flow_source, noisy_flow
from nudgeseg.metrics import object_ious, summarise
from nudgeseg.record import open_folder, write_episode
from nudgeseg.refine import labels
from worldgen.data import ShardReader
from worldgen.format import SHARDS_DIR, load_dataset_json, load_manifest
from worldgen.index import load_index
from worldgen.interactive import PileEnv, read_episode, replay


@pytest.fixture(scope="module")
def run():
    env = PileEnv("rocks", count=(3, 3))
    ep = run_episode(env, GroundTruthFlow(), seed=0)
    env.close()
    return env, ep


@pytest.fixture(scope="module")
def episode(run):
    return run[1]


@pytest.fixture(scope="module")
def written(run, tmp_path_factory):
    env, ep = run
    out = tmp_path_factory.mktemp("episodes")
    assert open_folder(out, env, {"sequence": "rocks"}, [0], 20) == [0]
    write_episode(out, env, ep)
    return out


def test_ground_truth_episode_segments_a_three_object_pile(episode):
    assert len(episode.info["objects"]) == 3
    pred = labels(episode.hypotheses, episode.info["instance"].shape)
    ious = object_ious(pred, episode.info["instance"], episode.info["objects"])
    s = summarise(ious, [episode.nudges])
    assert s.objects == 3 and s.dr50 == 100.0, ious
    # it ends because verification found no split (3.2.3), well before the nudge cap
    assert episode.verified and 1 <= episode.nudges < 20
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


def test_episode_is_a_shard_the_loader_and_inspect_read(run, written, tmp_path, capsys):
    import shutil
    import subprocess
    import sys

    def worldgen(args):  # the command line, as a user runs it (consumers import only worldgen's public modules)
        done = subprocess.run([sys.executable, "-m", "worldgen.cli.main", *args], capture_output=True, text=True)
        print(done.stdout)
        return done.returncode

    env, ep = run
    reader = ShardReader(written, modalities=["rgb", "instance"])
    refs = reader.shards["000000"]
    assert len(refs) == len(ep.steps) == len(env.frames)
    last = reader.read(refs[-1])
    assert (last["instance"].numpy().squeeze() == ep.steps[-1].instance).all()
    doc, samples = read_episode(written, 0)
    assert doc["seed"] == 0 and len(doc["actions"]) == len(ep.steps) - 1
    assert doc["summary"]["nudges"] == ep.nudges and doc["summary"]["verified"] == ep.verified
    assert (samples[-1]["hypothesis"] == ep.steps[-1].hypothesis).all()
    assert (samples[2]["observation"] == ep.steps[2].obs).all()
    assert worldgen(["inspect", str(written), "--verify"]) == 0
    assert "1/1 finished" in capsys.readouterr().out
    # the episode is in the shard index, once, whatever reruns write (opening the folder reads no manifest)
    assert write_episode(written, env, ep) == load_manifest(written / SHARDS_DIR / "000000")
    assert load_index(written, load_dataset_json(written)).shards.tolist() == [0]
    # a rerun keeps the finished episode; another configuration is refused
    assert open_folder(written, env, {"sequence": "rocks"}, [0], 20) == []
    with pytest.raises(FileExistsError, match="another spec"):
        open_folder(written, env, {"sequence": "ycb"}, [0], 20)
    # a damaged file is found
    copy = tmp_path / "copy"
    shutil.copytree(written, copy)
    npz = sorted((copy / SHARDS_DIR / "000000").glob("*.npz"))[-1]
    npz.write_bytes(npz.read_bytes()[:-10])
    assert worldgen(["inspect", str(copy), "--verify"]) == 1
    with pytest.raises(ValueError, match="checksum"):
        read_episode(copy, 0)


@pytest.mark.slow
def test_seed_and_actions_replay_the_episode(written):
    doc, _ = read_episode(written, 0)
    env = replay(doc["environment"], doc["seed"], doc["actions"])
    env.close()
    reader = ShardReader(written, modalities=["rgb", "instance"])
    refs = reader.shards["000000"]
    assert len(env.frames) == len(refs)
    for fr, ref in zip(env.frames, refs):
        got = reader.read(ref)
        assert (got["instance"].numpy().squeeze() == fr["instance"]).all()
        rgb = got["rgb"].numpy()
        assert np.array_equal(rgb if rgb.shape == fr["rgb"].shape else np.moveaxis(rgb, 0, -1), fr["rgb"])


def test_cli_run_writes_episode_and_sheet(tmp_path, capsys):
    assert (
        main(["run", "rocks", "--seed", "1", "--out", str(tmp_path), "--max-nudges", "3", "--resolution", "96,72"]) == 0
    )
    assert "seed 1" in capsys.readouterr().out
    doc, samples = read_episode(tmp_path, 1)
    assert doc["summary"]["nudges"] <= 3 and len(samples) == len(doc["actions"]) + 1
    assert (tmp_path / "sheets" / "000001.png").stat().st_size > 0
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


def test_summarize_pools_logged_episodes_and_names_bad_lines(tmp_path, capsys):
    log = tmp_path / "log.jsonl"
    row = dict(sequence="rocks", eps_m=0.0, eps_a=0.0, method="nudgeseg")
    log.write_text(
        json.dumps(dict(row, seed=0, ious=[1.0, 0.6], nudges=4))
        + "\n"
        + json.dumps(dict(row, seed=1, ious=[0.2], nudges=8))
        + "\n"
    )
    assert main(["summarize", str(log)]) == 0
    out = capsys.readouterr().out
    assert "| Rocks | 0 | 0 | nudgeseg | 2 | 0.60 | 66.7 | 33.3 | 0.80 | 6.0 | 3 | 0.87 / 94.1 / 91.1 / 0.89 |" in out
    assert main(["summarize", str(log), "--first", "1"]) == 0
    assert "| nudgeseg | 1 | 0.80 | 100.0 | 50.0 |" in capsys.readouterr().out
    log.write_text(log.read_text() + "{oops\n")
    assert main(["summarize", str(log)]) == 1
    assert "log.jsonl:3" in capsys.readouterr().err
