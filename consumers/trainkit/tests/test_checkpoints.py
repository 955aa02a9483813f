"""trainkit.checkpoints: a run starts, checkpoints, resumes where it stopped, and refuses a changed or clobbered run."""

from __future__ import annotations

import csv
import json

import pytest
import torch

from trainkit.checkpoints import save_checkpoint, start_run, write_logs

KEYS = ("data", "seed", "gate")


def _run(seed: int = 0):
    torch.manual_seed(seed)
    model = torch.nn.Linear(3, 2)
    return model, torch.optim.AdamW(model.parameters(), lr=0.1)


def _step(model, opt):
    opt.zero_grad()
    model(torch.ones(4, 3)).square().sum().backward()
    opt.step()


def test_resume_loads_the_last_epoch_and_keeps_its_log_rows(tmp_path):
    cfg = {"data": "a", "seed": 0, "gate": True, "epochs": 3}
    model, opt = _run()
    assert start_run(tmp_path, cfg, KEYS, model, opt, resume=False, log=lambda _: None) == (0, [])
    assert json.loads((tmp_path / "config.json").read_text()) == cfg
    history = []
    for epoch in range(2):
        _step(model, opt)
        history.append({"epoch": epoch, "loss": float(epoch)})
        save_checkpoint(tmp_path, model, opt, epoch, {"model_config": {"w": 3}})
        write_logs(tmp_path, history)
    history.append({"epoch": 2, "loss": 2.0, "late": 1.0})  # a row the checkpoint never reached
    write_logs(tmp_path, history)
    rows = list(csv.DictReader(open(tmp_path / "log.csv")))
    assert [r["epoch"] for r in rows] == ["0", "1", "2"] and rows[2]["late"] == "1.0" and rows[0]["late"] == ""
    assert torch.load(tmp_path / "last.pt", weights_only=False)["model_config"] == {"w": 3}

    again, opt2 = _run(seed=5)  # other weights: the checkpoint must replace them
    start, kept = start_run(tmp_path, cfg | {"epochs": 9}, KEYS, again, opt2, resume=True, log=lambda _: None)
    assert (start, kept) == (2, history[:2])
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), again.state_dict().values()))
    assert opt2.state_dict()["state"][0]["step"] == opt.state_dict()["state"][0]["step"]
    assert json.loads((tmp_path / "config.json").read_text())["epochs"] == 9  # what may change is rewritten


def test_a_changed_setting_or_an_existing_run_is_refused(tmp_path):
    cfg = {"data": "a", "seed": 0, "gate": True}
    model, opt = _run()
    start_run(tmp_path, cfg, KEYS, model, opt, resume=False)
    save_checkpoint(tmp_path, model, opt, 0)
    with pytest.raises(ValueError, match="cannot resume, seed was 0 and is now 1"):
        start_run(tmp_path, cfg | {"seed": 1}, KEYS, *_run(), resume=True)
    with pytest.raises(ValueError, match="--resume"):
        start_run(tmp_path, cfg, KEYS, *_run(), resume=False)
    assert not list(tmp_path.glob("*.tmp"))


def test_a_key_missing_from_an_old_run_takes_its_default(tmp_path):
    model, opt = _run()
    start_run(tmp_path, {"data": "a", "seed": 0}, ("data", "seed"), model, opt, resume=False)
    save_checkpoint(tmp_path, model, opt, 0)
    new = {"data": "a", "seed": 0, "gate": False}
    with pytest.raises(ValueError, match="gate was False and is now True"):
        start_run(tmp_path, new | {"gate": True}, KEYS, *_run(), resume=True, defaults={"gate": False})
    assert start_run(tmp_path, new, KEYS, *_run(), resume=True, defaults={"gate": False}, log=lambda _: None)[0] == 1
