"""The ``nudgeseg`` command: ``run`` one seeded episode, ``eval`` a sequence against Table 3.2 / 3.3."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from worldgen.format import atomic_write_bytes
from worldgen.interactive import SEQUENCES, THESIS_NAMES, PileEnv

from .episode import Params, run_episode
from .evaluate import METHODS, THESIS_TABLE_3_2, THESIS_TABLE_3_3, evaluate, table
from .flow import flow_source
from .metrics import object_ious, summarise
from .record import contact_sheet, open_folder, sheet_path, write_episode
from .refine import labels


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected W,H, got {text!r}") from None
    if w < 32 or h < 24:
        raise argparse.ArgumentTypeError(f"at least 32,24, got {text!r}")
    return w, h


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="nudgeseg", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)

    def common(p):
        p.add_argument("sequence", choices=sorted(SEQUENCES))
        p.add_argument(
            "--flow",
            default="gt",
            choices=["gt", "ajna", "auto"],
            help="flow for the policy: noisy ground truth, Ajna, or Ajna when installed",
        )
        p.add_argument("--eps-m", type=float, default=0.0, help="injected magnitude error, percent (Table 3.3)")
        p.add_argument("--eps-a", type=float, default=0.0, help="injected angle error, degrees (Table 3.3)")
        p.add_argument("--resolution", type=_resolution, default=(160, 120), help="W,H (default 160,120)")
        p.add_argument("--color", action="store_true", help="observe RGB instead of the monochrome camera")
        p.add_argument(
            "--renderer",
            choices=["raycast", "cycles"],
            default="raycast",
            help="who renders the observed images (the ground truth is always the exact ray cast)",
        )
        p.add_argument("--samples", type=int, default=8, help="Cycles samples per pixel (with --renderer cycles)")
        p.add_argument("--max-nudges", type=int, default=20)
        p.add_argument(
            "--first-point",
            choices=["farthest", "closest"],
            default="farthest",
            help="eq. 3.1's argmax (default) or the text's closest point",
        )

    run = sub.add_parser("run", help="one seeded episode: write it and its contact sheet")
    common(run)
    run.add_argument("--seed", type=int, default=0)
    run.add_argument(
        "--out", type=Path, required=True, help="episode folder (a WorldGen dataset: shards/<seed>, sheets/<seed>.png)"
    )

    ev = sub.add_parser("eval", help="IoU, DR50, DR75, IoU_s and nudges per method next to Table 3.2")
    common(ev)
    ev.add_argument("--episodes", type=int, default=25)
    ev.add_argument("--seed", type=int, default=0, help="first episode seed")
    ev.add_argument("--methods", default=",".join(METHODS), help=f"comma list of {', '.join(METHODS)}")
    ev.add_argument("--noise-study", action="store_true", help="NudgeSeg under each error of Table 3.3")
    ev.add_argument("--json", type=Path, help="write the results here")
    ev.add_argument("--record", type=Path, help="write every episode as a shard under this folder, one per method")
    ev.add_argument("--log", type=Path, help="append one JSON line per episode and method (scores as they come)")
    sm = sub.add_parser("summarize", help="Table 3.2 / 3.3 rows from eval --log files (also of unfinished runs)")
    sm.add_argument("logs", type=Path, nargs="+")
    sm.add_argument("--first", type=int, help="only each group's first N episode seeds")
    return ap


def _summarize(a) -> int:
    """One row per (sequence, injected error, method) over the episodes the logs hold."""
    groups: dict[tuple, dict[int, dict]] = {}
    for path in a.logs:
        for n, line in enumerate(path.read_text().splitlines(), 1):
            try:
                r = json.loads(line)
                key = (r["sequence"], r["eps_m"], r["eps_a"], r["method"])
                groups.setdefault(key, {})[int(r["seed"])] = r
            except (ValueError, KeyError) as exc:
                raise ValueError(f"{path}:{n}: not an eval --log line ({exc})") from None
    print(
        "| sequence | eps_M % | eps_A deg | method | episodes | IoU | DR50 % | DR75 % | IoU_s | nudges | objects | "
        "thesis IoU / DR50 / DR75 (/ IoU_s) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for (seq, em, ea, method), by_seed in sorted(
        groups.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2], METHODS.index(kv[0][3]))
    ):
        seeds = sorted(by_seed)[: a.first] if a.first else sorted(by_seed)
        s = summarise([x for sd in seeds for x in by_seed[sd]["ious"]], [by_seed[sd]["nudges"] for sd in seeds])
        ref = (
            THESIS_TABLE_3_2.get(seq, {}).get(method)
            if em == ea == 0
            else THESIS_TABLE_3_3.get((em, ea))
            if seq == "grassmoss" and method == "nudgeseg"
            else None
        )
        thesis = " / ".join(map(str, ref)) if ref else ""
        print(
            f"| {THESIS_NAMES.get(seq, seq)} | {em:g} | {ea:g} | {method} | {len(seeds)} | {s.iou:.2f} | "
            f"{s.dr50:.1f} | {s.dr75:.1f} | {s.iou_s:.2f} | {s.nudges:.1f} | {s.objects} | {thesis} |"
        )
    return 0


def _params(a) -> Params:
    if a.max_nudges < 1:
        raise ValueError(f"--max-nudges: must be >= 1, got {a.max_nudges}")
    return Params(max_nudges=a.max_nudges, first_point=a.first_point)


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    try:
        if a.command == "summarize":
            return _summarize(a)
        params = _params(a)
        if a.command == "run":
            return _run(a, params)
        return _eval(a, params)
    except (ValueError, OSError) as exc:
        print(f"nudgeseg: {exc}", file=sys.stderr)
        return 1


def _meta(a) -> dict:
    return dict(
        sequence=a.sequence,
        flow=a.flow,
        eps_m=a.eps_m,
        eps_a=a.eps_a,
        resolution=list(a.resolution),
        monochrome=not a.color,
        renderer=a.renderer,
        samples=a.samples,
    )


def _run(a, params: Params) -> int:
    env = PileEnv(a.sequence, resolution=a.resolution, monochrome=not a.color, renderer=a.renderer, samples=a.samples)
    try:
        config = dict(_meta(a), method="nudgeseg", params=repr(params))
        if a.seed in open_folder(a.out, env, config, [a.seed], params.max_nudges):
            ep = run_episode(env, flow_source(a.flow, a.eps_m, a.eps_a, seed=a.seed), a.seed, params)
            write_episode(a.out, env, ep)
            contact_sheet(ep, sheet_path(a.out, a.seed))
        else:
            print(f"{a.out}: episode {a.seed} already written", file=sys.stderr)
            return 0
    finally:
        env.close()
    s = summarise(
        object_ious(labels(ep.hypotheses, ep.info["instance"].shape), ep.info["instance"], ep.info["objects"]),
        [ep.nudges],
    )
    print(
        f"{a.sequence} seed {a.seed}: {s.objects} objects, {ep.nudges} nudges, IoU {s.iou:.2f}, "
        f"DR50 {s.dr50:.1f} %, DR75 {s.dr75:.1f} %  -> {a.out}"
    )
    return 0


def _eval(a, params: Params) -> int:
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    keep = None
    if a.record:
        seeds = list(range(a.seed, a.seed + a.episodes))

        def keep(method, seed, ep, env):
            folder = a.record / method
            if seed in open_folder(
                folder, env, dict(_meta(a), method=method, params=repr(params)), seeds, params.max_nudges
            ):
                write_episode(folder, env, ep)
                contact_sheet(ep, sheet_path(folder, seed))

    log = None
    if a.log:
        a.log.parent.mkdir(parents=True, exist_ok=True)

        def log(method, seed, ious, nudges):
            with open(a.log, "a") as f:
                f.write(json.dumps(dict(_meta(a), method=method, seed=seed, ious=ious, nudges=nudges)) + "\n")

    out = {"sequence": a.sequence, "episodes": a.episodes, "flow": a.flow}
    res = evaluate(
        a.sequence,
        a.episodes,
        methods,
        a.seed,
        a.eps_m,
        a.eps_a,
        a.flow,
        a.resolution,
        params,
        not a.color,
        keep,
        log,
        dict(renderer=a.renderer, samples=a.samples),
    )
    out["results"] = res
    print(table(a.sequence, res))
    if a.noise_study:
        study = {}
        print("\n| eps_M % | eps_A deg | IoU | DR50 % | DR75 % | thesis (GrassMoss) IoU / DR50 / DR75 |")
        print("| --- | --- | --- | --- | --- | --- |")
        for (em, ea), ref in THESIS_TABLE_3_3.items():
            r = evaluate(
                a.sequence,
                a.episodes,
                ["nudgeseg"],
                a.seed,
                em,
                ea,
                "gt",
                a.resolution,
                params,
                not a.color,
                render=dict(renderer=a.renderer, samples=a.samples),
            )["nudgeseg"]
            study[f"{em},{ea}"] = r
            print(f"| {em} | {ea} | {r['IoU']:.2f} | {r['DR50']:.1f} | {r['DR75']:.1f} | {' / '.join(map(str, ref))} |")
        out["noise_study"] = study
    if a.json:
        atomic_write_bytes(a.json, (json.dumps(out, indent=1) + "\n").encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
