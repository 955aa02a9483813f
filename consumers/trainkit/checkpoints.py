"""The run folder every training consumer keeps: start or resume a run, checkpoint an epoch, write the logs.

A run folder holds ``config.json`` (the settings), ``last.pt`` (model, optimiser and epoch, rewritten after
every epoch) and ``log.json`` / ``log.csv`` (one row per epoch). Every file is written to a temporary name
and renamed, so an interrupted run leaves the previous epoch's files whole, and ``--resume`` continues after
the last completed epoch. A resume is refused when a setting that defines the run (``keys``) changed.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import torch

LAST = "last.pt"


def start_run(
    out: str | Path,
    config: Mapping,
    keys: Iterable[str],
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    resume: bool,
    defaults: Mapping | None = None,
    map_location: torch.device | str | None = None,
    log: Callable[[str], None] = print,
) -> tuple[int, list[dict]]:
    """(first epoch to train, log rows kept) for the run in ``out``, and ``config.json`` written.

    With ``resume`` and a ``last.pt``, the model and optimiser are loaded from it once every setting in ``keys``
    equals the saved one (``defaults``: the value a key had in runs saved before it existed); without
    ``resume``, an existing ``last.pt`` is an error rather than overwritten."""
    out = Path(out)
    defaults = defaults or {}
    start, history = 0, []
    if resume and (out / LAST).is_file():
        saved = json.loads((out / "config.json").read_text())
        for key in keys:
            was = saved.get(key, defaults.get(key))
            if was != config.get(key):
                raise ValueError(f"{out}: cannot resume, {key} was {was!r} and is now {config.get(key)!r}")
        ck = torch.load(out / LAST, map_location=map_location, weights_only=False)
        model.load_state_dict(ck["state_dict"])
        optimizer.load_state_dict(ck["optimizer"])
        start = ck["epoch"] + 1
        if (out / "log.json").is_file():
            history = [h for h in json.loads((out / "log.json").read_text()) if h["epoch"] < start]
        log(f"resumed from {out / LAST} after epoch {ck['epoch']}")
    elif (out / LAST).is_file():
        raise ValueError(f"{out}: holds a run already ({LAST}); pass --resume to continue it or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    _atomic_text(out / "config.json", json.dumps(dict(config), indent=2) + "\n")
    return start, history


def save_checkpoint(
    out: str | Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer, epoch: int, extra: Mapping | None = None
) -> None:
    """``last.pt`` after ``epoch``: the model's and optimiser's state, the epoch and ``extra`` (e.g. the model
    config, so that ``last.pt`` loads like a saved model)."""
    path = Path(out) / LAST
    tmp = path.with_name(path.name + ".tmp")
    torch.save(
        {**(extra or {}), "state_dict": model.state_dict(), "optimizer": optimizer.state_dict(), "epoch": epoch}, tmp
    )
    tmp.replace(path)


def write_logs(out: str | Path, history: list[dict]) -> None:
    """``log.json`` and ``log.csv``: one row per epoch, the columns the union of the rows' keys."""
    out = Path(out)
    _atomic_text(out / "log.json", json.dumps(history, indent=1) + "\n")
    tmp = out / "log.csv.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for row in history for k in row)))
        w.writeheader()
        w.writerows(history)
    tmp.replace(out / "log.csv")


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)
