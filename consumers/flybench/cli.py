"""The ``flybench`` command: ``run`` flies a task spec's episodes closed-loop, ``summary`` tables benchmarks,
``replay`` renders a flown episode again.

``flybench run SPEC --perception gt --policy depth --out DIR [--episodes N]`` flies episode i = scene i
(N sets ``dataset.scenes``), writes each as a shard of DIR, resumes at the first unfinished one, and
writes ``DIR/summary.json`` and ``DIR/paths.png``. ``flybench summary DIR... [--reference DIR]`` prints
the table (path length increase against the reference benchmark, the ground-truth-depth run).
``flybench replay DIR --episode N --out SHEET.png [--modalities rgb,depth] [--renderer cycles]`` renders
episode N again along its flown poses (:mod:`flybench.replay`) into a contact sheet.
Errors print one line and exit 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from worldgen.format import FormatError
from worldgen.spec import SpecError
from worldgen.validate import load_checked_spec

from .agents import PERCEPTIONS, POLICIES, TOFS
from .episode import LATENCY, MAX_LATENCY, TIMEOUT
from .runner import SUMMARY_FILE, run_benchmark, summarise, table


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flybench", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="fly every episode of a task spec (forest, gap, dodge, street)")
    r.add_argument("spec")
    r.add_argument("--out", required=True)
    r.add_argument("--perception", choices=PERCEPTIONS, default="gt")
    r.add_argument("--policy", choices=POLICIES, required=True)
    r.add_argument("--episodes", type=int, help="number of episodes (sets dataset.scenes)")
    r.add_argument(
        "--timeout",
        type=float,
        default=TIMEOUT,
        help="simulated seconds per forest, gap or street episode (dodge: its throws)",
    )
    r.add_argument(
        "--latency",
        type=float,
        default=LATENCY,
        help=f"simulated seconds from a frame's capture to the decision on it (default {LATENCY:g}: "
        "the thesis's ~8 Hz pipeline; 0: the policy sees the present)",
    )
    r.add_argument(
        "--checkpoint",
        help="weights of the learned perception: TinyDepth's for --perception tinydepth (default: "
        "consumers/tinydepth/weights/tinydepth-s.pt), Ajna's for --perception ajna (default: "
        "consumers/ajna/weights/ajna_default.pt)",
    )
    r.add_argument(
        "--tof",
        choices=TOFS,
        default="realistic",
        help="the ToF of --perception tinydepth's rig: WorldGen's realistic VL53L5CX model (default: photon "
        "noise, dark and far zones lost) or the exact, noise-free reading (the upper bound)",
    )
    r.add_argument(
        "--renderer",
        choices=("raycast", "cycles"),
        help="what the perception sees (sets render.renderer; the spec's [render.cycles] samples "
        "apply, e.g. --set render.cycles.samples=4); truth and scoring stay ray-cast",
    )
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="spec override, as worldgen")
    r.add_argument("--quiet", action="store_true", help="no progress bar or table")
    s = sub.add_parser("summary", help="print the table of finished benchmarks")
    s.add_argument("dirs", nargs="+")
    s.add_argument(
        "--reference",
        help="benchmark of the same scenes with ground-truth depth: the path length increase of the rows of its task",
    )
    s.add_argument("--json", help="also write the summaries here")
    y = sub.add_parser("replay", help="render a flown episode again along its poses, into a contact sheet PNG")
    y.add_argument("dir")
    y.add_argument("--episode", type=int, default=0)
    y.add_argument("--out", required=True, help="the contact sheet (PNG)")
    y.add_argument("--modalities", default="rgb,depth", help="comma-separated (default rgb,depth)")
    y.add_argument("--renderer", choices=("raycast", "cycles"), help="default: the benchmark spec's")
    y.add_argument("--every", type=int, default=1, help="every n-th perception step (default 1: all)")
    return p


def _load_summary(d: str) -> dict:
    path = Path(d) / SUMMARY_FILE
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no summary (run `flybench run ... --out {d}` first)") from None
    except ValueError as e:
        raise FormatError(f"{path}: not JSON ({e})") from None


def _replay(args) -> int:
    from worldgen.format import MODALITIES
    from worldgen.preview import write_contact_sheet

    from .replay import replay

    modalities = tuple(m for m in args.modalities.split(",") if m)
    unknown = [m for m in modalities if m not in MODALITIES]
    if unknown or not modalities:
        raise ValueError(f"--modalities: unknown {', '.join(unknown) or '(none)'}; known: {', '.join(MODALITIES)}")
    if args.every < 1:
        raise ValueError(f"--every: must be >= 1, got {args.every}")
    frames = list(replay(args.dir, args.episode, modalities, args.renderer))[:: args.every]
    labels = [f"episode {args.episode} step {k * args.every}" for k in range(len(frames))]
    write_contact_sheet(frames, args.out, columns=modalities, labels=labels)
    print(f"{args.out}: {len(frames)} perception steps of episode {args.episode}")
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            import torch

            # one core per vehicle, as the thesis's companion computers run it; intra-op threads on a
            # shared machine made TinyDepth-S ~200x slower per frame (4 ms -> 0.8-2.4 s on 2 loaded cores)
            torch.set_num_threads(1)
            if args.episodes is not None and args.episodes < 1:
                raise ValueError(f"--episodes: must be >= 1, got {args.episodes}")
            if not args.timeout > 0:
                raise ValueError(f"--timeout: must be > 0 s, got {args.timeout}")
            if not 0 <= args.latency <= MAX_LATENCY:
                raise ValueError(f"--latency: must be in [0, {MAX_LATENCY:g}] s, got {args.latency}")
            sets = (
                list(args.set)
                + ([f"dataset.scenes={args.episodes}"] if args.episodes else [])
                + ([f"render.renderer={args.renderer}"] if args.renderer else [])
            )
            spec = load_checked_spec(args.spec, sets)
            summary = run_benchmark(
                spec,
                args.out,
                args.perception,
                args.policy,
                args.timeout,
                progress=not args.quiet,
                latency=args.latency,
                checkpoint=args.checkpoint,
                tof=args.tof,
            )
            if not args.quiet:
                print(table([summary]))
            return 0
        if args.command == "replay":
            return _replay(args)
        ref = _load_summary(args.reference) if args.reference else None
        summaries = []
        for d in args.dirs:
            s = _load_summary(d)
            same_task = ref is not None and ref["task"] == s["task"]  # episodes of the same scenes
            summaries.append(
                {
                    **{k: s[k] for k in ("task", "perception", "policy")},
                    **summarise(s["per_episode"], ref["per_episode"] if same_task else None),
                    "dir": d,
                }
            )
        print(table(summaries))
        if args.json:
            Path(args.json).write_text(json.dumps(summaries, indent=1) + "\n")
        return 0
    except (SpecError, FormatError, FileExistsError, FileNotFoundError, ValueError) as e:
        print(f"flybench: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            "flybench: interrupted; rerun the same command to resume at the first unfinished episode", file=sys.stderr
        )
        return 130


if __name__ == "__main__":
    sys.exit(main())
