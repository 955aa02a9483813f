"""The closed loop end to end: determinism, the reference policies' failures, ground-truth success, resume."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flybench.store as store
from flybench.cli import main
from flybench.runner import fly_episode, run_benchmark
from worldgen.data import ShardReader
from worldgen.format import SHARDS_DIR, load_dataset_json
from worldgen.index import load_index
from worldgen.spec import load_spec

SPECS = Path(__file__).resolve().parents[3] / "scenespecs"
SMALL = ["camera.resolution=[64,48]"]


def _forest(*extra):
    return load_spec(SPECS / "forest.toml", [*SMALL, *extra])


def test_an_episode_is_deterministic_from_its_seed():
    spec = _forest()
    _, a = fly_episode(spec, 1, "gt", "depth")
    _, b = fly_episode(spec, 1, "gt", "depth")
    _, c = fly_episode(spec, 2, "gt", "depth")
    assert len(a.trajectory) > 10
    assert a.trajectory.tobytes() == b.trajectory.tobytes()
    assert a.decisions.tobytes() == b.decisions.tobytes()
    assert a.trajectory.tobytes() != c.trajectory.tobytes()


def test_holding_still_is_hit_in_the_dodge_scene():
    spec = load_spec(SPECS / "dodge.toml", SMALL)
    world, ep = fly_episode(spec, 0, "gt", "hold")
    throws = {t.instance_id: t for t in world.scene.task.throws}
    assert ep.outcome == "collision" and ep.hit_id in throws
    assert throws[ep.hit_id].hit  # the generator's own closed-form verdict for a robot that holds still
    assert ep.metrics["path_length"] < 1e-3  # Loiter held the hover point
    assert ep.metrics["safe_point_error"] is None  # holding still heads for no safe point
    # hit no earlier than the throw's launch, no later than its closest approach
    assert throws[ep.hit_id].launch_time <= ep.trajectory[-1, 0] <= throws[ep.hit_id].closest_time + 1 / 24


def test_flying_straight_crashes_into_the_first_obstacle_on_the_line():
    spec = _forest()
    world, ep = fly_episode(spec, 0, "gt", "straight")
    r = world.robot_radius
    # independently: the first cylinder whose footprint, grown by the robot radius, crosses the line y = 0
    on_line = [
        (o.position[0] - math.sqrt((o.radius + r) ** 2 - o.position[1] ** 2), o)
        for o in world.scene.task.obstacles
        if abs(o.position[1]) < o.radius + r
    ]
    assert on_line, "the scene must have an obstacle on the straight line"
    x_contact, first = min(on_line, key=lambda c: c[0])
    assert ep.outcome == "collision" and ep.hit_id == first.instance_id
    assert abs(ep.trajectory[-1, 1] - x_contact) < 0.1  # within one control tick at 1.5 m/s
    assert np.allclose(ep.trajectory[:, 2], 0.0, atol=1e-6)  # straight: no sideways drift


def test_ground_truth_depth_succeeds_in_a_solvable_forest():
    spec = _forest("generator.forest.density=0.3")
    assert spec.generator.forest.solvable
    for index in range(2):
        world, ep = fly_episode(spec, index, "gt", "depth")
        assert ep.outcome == "goal", f"scene {index}: {ep.metrics}"
        assert ep.trajectory[-1, 1] >= world.goal[0] and ep.metrics["min_clearance"] > 0
        # the policy's safe point is scored against the task's ideal one (NaN steps skipped)
        assert 0 <= ep.metrics["safe_point_error"] < 64 and np.isfinite(ep.safe_points[:, 2:]).any()


def test_the_vehicle_takes_off_over_mavlink_before_the_task():
    spec = _forest()
    world, ep = fly_episode(spec, 0, "gt", "straight", timeout=1.0)
    tr = ep.trajectory
    climb = tr[tr[:, 0] < 0]
    assert len(climb) > 10 and climb[0, 3] == 0.0  # on the ground at the start, below it
    assert np.isnan(climb[:, 8]).all() and climb[:, 3].max() < world.start[2] + 0.2  # no task yet, no overshoot
    at_start = tr[tr[:, 0] >= 0][0]
    assert abs(at_start[3] - world.start[2]) < 0.03 and np.allclose(at_start[1:3], world.start[:2], atol=1e-6)
    assert ep.metrics["takeoff_time"] == pytest.approx(-tr[0, 0]) and ep.metrics["takeoff_time"] > 0.5


def test_latency_delays_what_the_policy_sees():
    spec = _forest("generator.forest.density=0.3")
    _, late = fly_episode(spec, 1, "gt", "depth", timeout=3.0)
    _, now = fly_episode(spec, 1, "gt", "depth", timeout=3.0, latency=0.0)
    assert np.allclose(now.captured, now.decisions[:, 0])
    assert np.allclose(late.captured[1:], late.decisions[1:, 0] - 1 / 8)
    assert late.trajectory.tobytes() != now.trajectory.tobytes()


def test_tinydepth_flies_from_a_checkpoint_on_the_vehicle_rig(tmp_path):
    import flybench.agents as agents
    from tinydepth.model import build
    from tinydepth.train import save_model

    torch = pytest.importorskip("torch")
    torch.manual_seed(0)
    ckpt = tmp_path / "td.pt"
    save_model(ckpt, build("tinydepth-s"))  # untrained: the adapter, not the network, is under test
    seen = []
    real = agents.TinyDepthPerception.__call__

    def spy(self, frame, world):
        seen.append(frame)
        return real(self, frame, world)

    agents.TinyDepthPerception.__call__ = spy
    try:
        spec = _forest("generator.forest.density=0.3")
        _, a = fly_episode(spec, 0, "tinydepth", "depth", timeout=1.0, checkpoint=ckpt)
        _, b = fly_episode(spec, 0, "tinydepth", "depth", timeout=1.0, checkpoint=ckpt)
    finally:
        agents.TinyDepthPerception.__call__ = real
    assert len(a.decisions) == 8 and a.trajectory.tobytes() == b.trajectory.tobytes()  # t = 0 .. 7/8 s
    assert seen[0]["rgb"].shape == (agents.RIG_SIZE, agents.RIG_SIZE, 3)  # the rig's own square camera
    assert a.depth == [] and np.isfinite(a.safe_points[:, :2]).all()  # the policy's point, mapped to the scene camera
    assert np.abs(a.decisions[:, 4]).max() > 0  # it steered on what the network predicted
    out = tmp_path / "missing"
    assert (
        main(
            [
                "run",
                str(SPECS / "forest.toml"),
                "--perception",
                "tinydepth",
                "--policy",
                "depth",
                "--checkpoint",
                str(tmp_path / "nope.pt"),
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 1
    )
    assert not out.exists()


def test_cycles_renders_what_the_perception_sees(monkeypatch):
    from worldgen.renderers.cycles import CyclesRenderer

    calls = []
    real = CyclesRenderer.render
    monkeypatch.setattr(
        CyclesRenderer, "render", lambda self, scene, c, mods: calls.append(set(mods)) or real(self, scene, c, mods)
    )
    spec = load_spec(
        SPECS / "dodge.toml", ["camera.resolution=[32,24]", "render.renderer=cycles", "render.cycles.samples=2"]
    )
    world, ep = fly_episode(spec, 0, "dis_medium", "dodge", keep_depth=True)
    assert calls and len(calls) == len(ep.decisions) and all(m == {"rgb"} for m in calls)  # perception only
    truth = world.render(ep.poses[2], ep.captured[2], ("depth",))["depth"]  # the stored depth stays ray-cast
    assert np.array_equal(truth, ep.depth[2])


class _Killed(Exception):
    pass


def test_a_killed_benchmark_resumes_at_the_first_unfinished_episode(tmp_path, monkeypatch):
    spec = _forest("dataset.scenes=3", "generator.forest.density=0.3")
    clean = tmp_path / "clean"
    run_benchmark(spec, clean, "gt", "depth", timeout=4.0, progress=False)
    out = tmp_path / "killed"
    real = store.write_frame

    def dies_in_episode_1(folder, stem, arrays, meta):
        if stem.startswith("000001-") and stem.endswith("-0005"):
            raise _Killed  # mid-shard, files of the episode already on disk
        return real(folder, stem, arrays, meta)

    monkeypatch.setattr(store, "write_frame", dies_in_episode_1)
    with pytest.raises(_Killed):
        run_benchmark(spec, out, "gt", "depth", timeout=4.0, progress=False)
    shards = sorted(p.name for p in (out / SHARDS_DIR).iterdir())
    assert shards == ["000000"]  # nothing half-written: episode 1 left no folder
    monkeypatch.setattr(store, "write_frame", real)
    import flybench.runner as runner

    flown = []
    real_fly = runner.fly_episode
    monkeypatch.setattr(runner, "fly_episode", lambda spec, i, *a, **k: flown.append(i) or real_fly(spec, i, *a, **k))
    summary = run_benchmark(spec, out, "gt", "depth", timeout=4.0, progress=False)
    assert flown == [1, 2] and summary["episodes"] == 3
    for folder in (clean, out):  # every episode in the shard index, once (opening the folder reads no manifest)
        assert load_index(folder, load_dataset_json(folder)).shards.tolist() == [0, 1, 2]
    for i in ("000000", "000001", "000002"):  # byte-identical to an uninterrupted run
        for f in sorted((clean / SHARDS_DIR / i).iterdir()):
            assert f.read_bytes() == (out / SHARDS_DIR / i / f.name).read_bytes(), f
    strip = lambda rows: [{k: v for k, v in r.items() if not k.endswith("_latency")} for r in rows]  # noqa: E731
    assert strip(summary["per_episode"]) == strip(run_benchmark(spec, clean, "gt", "depth", 4.0, False)["per_episode"])


def test_episodes_are_shards_the_loader_and_inspect_read(tmp_path):
    spec = _forest("dataset.scenes=1", "generator.forest.density=0.3")
    out = tmp_path / "b"
    run_benchmark(spec, out, "gt", "depth", timeout=2.0, progress=False)
    reader = ShardReader(out)
    refs = reader.shards["000000"]
    metrics, arrays = store.read_episode(out, 0)
    assert len(refs) == len(arrays["decisions"]) and metrics["outcome"] == "timeout"
    s = reader.read(refs[4])
    assert s["depth"].shape == (1, 48, 64) and float(s["timestamp"]) == pytest.approx(4 / 8)
    # the stored camera pose is the flown one the decision acted on: the vehicle's position one
    # perception latency (1/8 s, 3 ticks at 24 Hz) before the decision
    tick = int(np.searchsorted(arrays["trajectory"][:, 0], arrays["decisions"][4, 0]))
    assert arrays["captured"][4] == pytest.approx(arrays["decisions"][4, 0] - 1 / 8)
    assert np.allclose(s["camera_to_world"][:3, 3].numpy(), arrays["trajectory"][tick - 3, 1:4])
    assert not np.allclose(s["camera_to_world"][:3, 3].numpy(), arrays["trajectory"][tick, 1:4])
    assert (out / "paths.png").read_bytes()[:4] == b"\x89PNG"
    cli = [sys.executable, "-m", "worldgen.cli.main", "inspect", str(out), "--verify"]
    assert subprocess.run(cli, capture_output=True).returncode == 0
    victim = out / SHARDS_DIR / "000000" / "episode.npz"
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 1
    victim.write_bytes(bytes(data))
    assert subprocess.run(cli, capture_output=True).returncode == 1
    with pytest.raises(ValueError, match="episode.npz: checksum mismatch"):
        store.read_episode(out, 0)


def _gap(*extra):
    return load_spec(SPECS / "gap.toml", ["camera.resolution=[160,120]", *extra])  # 8 cm to spare: 64x48 is too coarse


def _through_a_hole(task, p: np.ndarray, r: float) -> bool:
    """Independently of the loop: the point p on the wall's face is a robot-clearing point of a hole."""
    from shapely.geometry import Point, Polygon

    uv = np.asarray(task.wall_axes) @ (p - task.wall_origin)
    return any(Polygon(o).contains(Point(uv).buffer(r) if r > 0 else Point(uv)) for o in task.outlines)


def test_ground_truth_depth_flies_through_the_gap():
    spec = _gap()
    for index in range(3):
        world, ep = fly_episode(spec, index, "gt", "gap")
        assert ep.outcome == "goal", f"scene {index}: {ep.metrics}"
        tr = ep.trajectory
        assert ep.metrics["min_clearance"] > 0 and tr[-1, 2] > world.scene.task.wall_origin[1]
        k = int(np.argmax(tr[:, 2] >= world.scene.task.wall_origin[1]))  # the first tick behind the face
        assert _through_a_hole(world.scene.task, tr[k, 1:4], 0.0)
        assert ep.metrics["safe_point_error"] is not None  # scored against eq. 5.12's ideal point


def test_flying_straight_at_the_gap_wall_crashes_where_no_hole_is():
    spec = _gap()
    for index in range(2):
        world, ep = fly_episode(spec, index, "gt", "straight")
        start, task = world.start, world.scene.task
        ahead = np.array([start[0], task.wall_origin[1], start[2]])  # where the straight line meets the face
        assert not _through_a_hole(task, ahead, world.robot_radius)
        assert ep.outcome == "collision" and ep.hit_id == task.wall_id
        assert abs(ep.trajectory[-1, 2] - (task.wall_origin[1] - world.robot_radius)) < 0.1


def test_cli_errors_are_one_line_and_write_nothing(tmp_path, capsys):
    out = tmp_path / "pile"
    assert main(["run", str(SPECS / "pile.toml"), "--policy", "depth", "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == (
        "flybench: generator.kind: flybench flies forest, dodge, gap, city scenes (city: the car's street "
        "task), got 'pile'"
    )
    assert not out.exists()
    assert main(["run", str(SPECS / "forest.toml"), "--policy", "depth", "--out", str(out), "--episodes", "0"]) == 1
    assert capsys.readouterr().err.strip() == "flybench: --episodes: must be >= 1, got 0"
    # a policy that reads what the perception does not give (dodging needs an obstacle mask, TinyDepth gives depth)
    dodge = ["run", str(SPECS / "dodge.toml"), "--perception", "tinydepth", "--policy", "dodge", "--out", str(out)]
    assert main(dodge) == 1
    assert capsys.readouterr().err.strip() == (
        "flybench: --policy dodge: reads obstacle, which --perception tinydepth does not give (it gives depth)"
    )
    assert not out.exists()
    assert main([*dodge[:3], "gt", "--policy", "uncertainty", *dodge[-2:]]) == 1
    assert "reads score, which --perception gt does not give" in capsys.readouterr().err
    d = tmp_path / "b"
    assert (
        main(
            [
                "run",
                str(SPECS / "forest.toml"),
                "--policy",
                "hold",
                "--out",
                str(d),
                "--episodes",
                "1",
                "--timeout",
                "0.5",
                "--set",
                "camera.resolution=[32,24]",
                "--quiet",
            ]
        )
        == 0
    )
    # the same folder with another policy is refused before anything is flown
    assert (
        main(
            [
                "run",
                str(SPECS / "forest.toml"),
                "--policy",
                "straight",
                "--out",
                str(d),
                "--episodes",
                "1",
                "--timeout",
                "0.5",
                "--set",
                "camera.resolution=[32,24]",
                "--quiet",
            ]
        )
        == 1
    )
    assert "holds a dataset of another spec" in capsys.readouterr().err
    assert main(["summary", str(d)]) == 0 and "forest" in capsys.readouterr().out
    shutil.rmtree(d)


@pytest.mark.parametrize("perception", ["dis_medium", "ajna"])
def test_flow_uncertainty_perceptions_fly_and_write(tmp_path, perception):
    spec = load_spec(SPECS / "dodge.toml", ["camera.resolution=[96,72]", "dataset.scenes=1"])
    summary = run_benchmark(spec, tmp_path / perception, perception, "dodge", progress=False)
    (row,) = summary["per_episode"]
    assert row["perception"] == perception and row["outcome"] in ("timeout", "collision")
    _, arrays = store.read_episode(tmp_path / perception, 0)
    assert len(arrays["decisions"]) == len(ShardReader(tmp_path / perception).shards["000000"])
    assert not arrays["decisions"][0, 1:].any()  # the first frame has no pair: nothing seen, neutral sticks


def test_forest_navigation_from_flow_uncertainty_steers():
    spec = _forest("generator.forest.density=0.3", "camera.resolution=[96,72]")
    _, ep = fly_episode(spec, 0, "dis_medium", "uncertainty", timeout=2.0)
    assert ep.outcome in ("timeout", "collision") and len(ep.decisions) > 4
    assert np.abs(ep.decisions[1:, 4]).max() > 0 and np.isfinite(ep.safe_points[1:, 0]).all()  # v_free taken


def test_tinydepth_reads_the_realistic_tof_by_default_and_the_exact_one_when_asked(tmp_path):
    import flybench.agents as agents
    from flybench.world import TaskWorld, camera_pose
    from tinydepth.model import build
    from tinydepth.train import save_model
    from worldgen.pipeline import generate_scene

    ckpt = tmp_path / "td.pt"
    save_model(ckpt, build("tinydepth-s"))
    world = TaskWorld(generate_scene(_forest("generator.forest.density=0.5"), 0))
    pose = camera_pose(world.start, world.start_yaw)

    def reading(tof, seed):
        p = agents.make_perception("tinydepth", ckpt, tof, seed)
        frame = world.render(pose, 0.0, p.modalities(world), p.camera(world))
        return [t.numpy() for t in p.reading(frame, world)]

    (exact, exact_ok), (real, real_ok) = reading("exact", 0), reading("realistic", 0)
    assert exact_ok.sum() > 32  # the forest fills most zones within the 4 m range
    assert np.array_equal(real, reading("realistic", 0)[0])  # drawn from the episode's seed
    assert not np.array_equal(real, reading("realistic", 1)[0])
    both = exact_ok & real_ok
    assert both.any() and not np.array_equal(real[both], exact[both])  # photon noise on the ranges
    assert (exact_ok & ~real_ok).any()  # dark or far zones lose their target
    assert np.abs(real[both] - exact[both]).max() < 0.5  # noise, not nonsense
    with pytest.raises(ValueError, match="--tof: one of realistic, exact"):
        agents.make_perception("tinydepth", ckpt, "noisy")
    spec = _forest()
    assert store.run_config(spec, "tinydepth", "depth", 1.0, 0.125, ckpt)["tof"] == "realistic"
    assert store.run_config(spec, "tinydepth", "depth", 1.0, 0.125, ckpt, "exact")["tof"] == "exact"
    assert store.run_config(spec, "gt", "depth", 1.0, 0.125)["tof"] is None  # only TinyDepth has a ToF


def test_ajna_flies_the_checkpoint_it_is_given_and_records_its_sha256(tmp_path, capsys):
    import hashlib

    from ajna.predict import DEFAULT_CHECKPOINT

    copy = tmp_path / "ajna_copy.pt"
    shutil.copyfile(DEFAULT_CHECKPOINT, copy)
    sha = hashlib.sha256(copy.read_bytes()).hexdigest()
    spec = _forest()
    assert store.run_config(spec, "ajna", "uncertainty", 1.0, 0.125, copy)["weights_sha256"] == sha
    assert store.run_config(spec, "ajna", "uncertainty", 1.0, 0.125)["weights_sha256"] == sha  # the default
    assert store.run_config(spec, "dis_medium", "uncertainty", 1.0, 0.125)["weights_sha256"] is None
    out = tmp_path / "fly"
    argv = ["run", str(SPECS / "forest.toml"), "--perception", "ajna", "--policy", "uncertainty", "--out", str(out)]
    assert main([*argv, "--checkpoint", str(tmp_path / "nope.pt"), "--quiet"]) == 1
    assert capsys.readouterr().err.strip() == f"flybench: --checkpoint: {tmp_path / 'nope.pt'}: no Ajna checkpoint"
    assert not out.exists()


def test_a_replayed_episode_gives_back_its_stored_depth_and_more(tmp_path):
    """Replay regenerates the scene from dataset.json and renders at the stored poses and capture times: the
    exact ray caster's depth is the shard's bit for bit, and other modalities come with it."""
    from flybench.replay import replay

    spec = _forest("dataset.scenes=1", "generator.forest.density=0.3")
    out = tmp_path / "b"
    run_benchmark(spec, out, "gt", "depth", timeout=2.0, progress=False)
    reader = ShardReader(out)
    refs = reader.shards["000000"]
    frames = list(replay(out, 0, ("depth", "rgb")))
    assert len(frames) == len(refs) > 4
    for k in (0, 4, len(refs) - 1):
        stored = reader.read(refs[k])["depth"].numpy()[0]
        assert np.array_equal(frames[k]["depth"], stored)
        assert frames[k]["rgb"].shape == (48, 64, 3)
    assert not np.array_equal(frames[0]["depth"], frames[-1]["depth"])  # it flew
    assert main(["replay", str(out), "--out", str(tmp_path / "sheet.png"), "--every", "4"]) == 0
    assert (tmp_path / "sheet.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["replay", str(out), "--episode", "3", "--out", str(tmp_path / "x.png")]) == 1  # not flown
    assert main(["replay", str(out), "--modalities", "colour", "--out", str(tmp_path / "y.png")]) == 1
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "y.png").exists()
