"""Training: a run interrupted after an epoch and resumed (here also shortened) ends with the same weights as an
uninterrupted one;
logs and the lr schedule; refusing to overwrite a run."""

import json

import pytest
import torch

from ajna.train import TrainConfig, load_model, lr_at, train


class Stop(Exception):
    pass


def _cfg(pile, out):
    return TrainConfig(
        data=str(pile),
        out=str(out),
        val_data=str(pile),
        model="ajna-s",
        crop=(48, 32),
        epochs=2,
        lr_drop_epoch=1,
        batch_size=2,
        lr=1e-3,
        seed=1,
        max_pairs=4,
        threads=1,
    )


def test_resume_is_exact(pile, tmp_path):
    whole = train(_cfg(pile, tmp_path / "a"), log=lambda s: None)

    def stop_after_first_epoch(line):
        if line.startswith("epoch 0"):
            raise Stop

    longer = _cfg(pile, tmp_path / "b")
    longer.epochs = 3  # planned longer, cut short on resume: the schedule of epochs 0-1 is the same
    with pytest.raises(Stop):
        train(longer, log=stop_after_first_epoch)
    assert not (tmp_path / "b" / "model.pt").exists()
    with pytest.raises(ValueError, match="pass --resume"):
        train(_cfg(pile, tmp_path / "b"), log=lambda s: None)
    resumed = train(_cfg(pile, tmp_path / "b"), resume=True, log=lambda s: None)
    a, b = load_model(whole)[0].state_dict(), load_model(resumed)[0].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)

    log = json.loads((tmp_path / "b" / "log.json").read_text())
    assert [r["epoch"] for r in log] == [0, 1] and [r["lr"] for r in log] == [1e-3, 1e-4]
    assert {"train_total", "train_epe", "val_epe", "val_loss", "seconds"} <= set(log[0])
    assert (tmp_path / "b" / "log.csv").read_text().startswith("epoch,lr,train_total")
    cfg = _cfg(pile, tmp_path / "b")
    cfg.seed = 2
    with pytest.raises(ValueError, match="cannot resume, seed was 1"):
        train(cfg, resume=True, log=lambda s: None)


def test_schedule_and_bad_config(pile, tmp_path):
    cfg = _cfg(pile, tmp_path / "c")
    assert [lr_at(cfg, e) for e in range(3)] == [1e-3, 1e-4, 1e-4]
    cfg.model = "nope"
    with pytest.raises(ValueError, match="unknown 'nope'"):
        train(cfg)


def test_several_datasets_are_pooled(pile, tmp_path):
    from ajna.data import AjnaPairs
    from ajna.train import _training_pairs

    cfg = _cfg(pile, tmp_path / "d")
    cfg.data = [str(pile), str(pile)]
    pooled = _training_pairs(cfg)
    single = AjnaPairs(str(pile), augment=True, crop=cfg.crop, seed=cfg.seed)
    assert len(pooled) == 2 * len(single)
    pooled.set_epoch(3)
    single.set_epoch(3)
    assert torch.equal(pooled[0]["input"], single[0]["input"])  # the first dataset keeps a lone dataset's draws
    assert not torch.equal(pooled[len(single)]["input"], single[0]["input"])  # the second draws its own
    cfg.max_pairs = None
    cfg.epochs = 1
    log = []
    train(cfg, log=log.append)
    assert f"{2 * len(single)} training pairs" in log[0]


def test_bn_pass_recomputes_exact_mean_statistics(pile, tmp_path):
    from ajna.train import _training_pairs

    cfg = _cfg(pile, tmp_path / "e")
    cfg.epochs, cfg.lr_drop_epoch, cfg.bn_pass, cfg.static_pairs = 1, None, True, 0.25
    path = train(cfg, log=lambda s: None)
    model = load_model(path)[0]
    last = torch.load(tmp_path / "e" / "last.pt", weights_only=False)["state_dict"]
    assert not torch.equal(model.state_dict()["stem.0.1.running_mean"], last["stem.0.1.running_mean"])

    # the first BatchNorm's statistics are the mean of the batch means of its input over the pass's batches
    train_set = _training_pairs(cfg)
    subset = torch.utils.data.Subset(train_set, list(range(cfg.max_pairs)))
    train_set.set_epoch(cfg.epochs)
    order = torch.Generator().manual_seed(cfg.seed * 100_003 + cfg.epochs)
    batches = torch.utils.data.DataLoader(subset, batch_size=cfg.batch_size, shuffle=True, generator=order)
    conv = model.stem[0][0]
    with torch.no_grad():
        means = [conv(b["input"]).mean(dim=(0, 2, 3)) for b in batches]
    assert torch.allclose(model.stem[0][1].running_mean, torch.stack(means).mean(0), atol=1e-5)
    log = json.loads((tmp_path / "e" / "log.json").read_text())
    assert "val_epe_bn" in log[-1]


def test_full_target_trains_on_occluded_pixels_and_is_part_of_the_run(pile, tmp_path):
    from ajna.data import AjnaPairs
    from ajna.train import _training_pairs

    cfg = _cfg(pile, tmp_path / "f")
    cfg.epochs, cfg.lr_drop_epoch, cfg.target = 1, None, "full"
    pairs = _training_pairs(cfg)
    label = AjnaPairs(str(pile), full=True)
    pairs.set_epoch(0)
    seen = sum(int(pairs[i]["valid"].sum()) for i in range(len(pairs)))
    plain = AjnaPairs(str(pile), augment=True, crop=cfg.crop, seed=cfg.seed)
    valid = sum(int(plain[i]["valid"].sum()) for i in range(len(plain)))
    assert seen > valid  # the loss's mask reaches the pixels flow_fw_valid drops
    assert any((label[i]["full_valid"] & ~label[i]["valid"]).any() for i in range(len(label)))

    log = []
    train(cfg, log=log.append)
    assert "(full target)" in log[0]
    assert json.loads((tmp_path / "f" / "config.json").read_text())["target"] == "full"
    cfg.target, cfg.epochs = "valid", 2
    with pytest.raises(ValueError, match="cannot resume, target was 'full'"):
        train(cfg, resume=True, log=lambda s: None)

    weighted = _cfg(pile, tmp_path / "f2")  # a float weight mask trains as the boolean one does
    weighted.epochs, weighted.lr_drop_epoch, weighted.target, weighted.occluded_weight = 1, None, "full", 5.0
    train(weighted, log=lambda s: None)
    row = json.loads((tmp_path / "f2" / "log.json").read_text())[0]
    assert row["train_total"] > 0 and json.loads((tmp_path / "f2" / "config.json").read_text())["occluded_weight"] == 5


def test_init_starts_a_second_stage_from_an_earlier_model(pile, tmp_path):
    first = _cfg(pile, tmp_path / "g1")
    first.epochs, first.lr_drop_epoch = 1, None
    start = train(first, log=lambda s: None)
    second = _cfg(pile, tmp_path / "g2")
    second.epochs, second.lr_drop_epoch, second.lr, second.target, second.init = 1, None, 1e-12, "full", str(start)
    a, b = load_model(start)[0].state_dict(), load_model(train(second, log=lambda s: None))[0].state_dict()
    weights = [k for k in a if k.endswith("weight") and a[k].dim() == 4]
    assert weights and all(torch.allclose(a[k], b[k], atol=1e-9) for k in weights)  # lr ~0: the start's weights
    fresh = _cfg(pile, tmp_path / "g3")
    fresh.epochs, fresh.lr_drop_epoch, fresh.lr = 1, None, 1e-12
    c = load_model(train(fresh, log=lambda s: None))[0].state_dict()
    assert not all(torch.allclose(a[k], c[k], atol=1e-6) for k in weights)

    other = _cfg(pile, tmp_path / "g4")
    other.model, other.init = "ajna", str(start)
    with pytest.raises(ValueError, match="init: .* is a .* model, not this run's"):
        train(other, log=lambda s: None)
    other.model, other.loss = "ajna-s", "kendall"
    with pytest.raises(ValueError, match="init: .* was trained with loss ajna"):
        train(other, log=lambda s: None)
