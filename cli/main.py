"""The ``worldgen`` command: render, validate, schema, inspect, preview, view, export, upgrade.

User errors print one line ``worldgen: error: ...`` and exit 1, having written nothing; so do
environmental ones (a full disk, a read-only or missing folder: the file and the reason). Ctrl-C
(SIGINT) and SIGTERM (a batch scheduler's wall-time limit) stop the workers, leave only resumable
state and print one line; the exit status is 128 + the signal number.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

from worldgen.format import COMPRESSIONS, FormatError


def _spec(args):
    from worldgen.validate import load_checked_spec

    overrides = list(args.set or [])
    if getattr(args, "renderer", None):
        overrides.append(f'render.renderer="{args.renderer}"')
    return load_checked_spec(args.spec, overrides)


def cmd_validate(args) -> int:
    spec = _spec(args)
    n = spec.dataset.scenes * spec.dataset.frames
    print(
        f"{args.spec}: ok ({spec.dataset.name}: {spec.dataset.scenes} scenes x {spec.dataset.frames} frames = "
        f"{n} samples, generator {spec.generator.kind}, renderer {spec.render.renderer})"
    )
    return 0


def cmd_schema(args) -> int:
    from worldgen.spec import json_schema

    print(json.dumps(json_schema(), indent=2))
    return 0


def cmd_render(args) -> int:
    from worldgen.jobs import jobqueue_cluster, render_dataset

    spec = _spec(args)
    if args.print_job_script:
        if not args.cluster:
            raise UsageError("--print-job-script needs --cluster slurm|pbs|sge|lsf")
        with jobqueue_cluster(args.cluster) as cluster:
            print(cluster.job_script())
        return 0
    report = render_dataset(
        spec,
        args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        cluster=args.cluster,
        retries=args.retries,
        progress=not args.quiet,
        repair=args.repair,
    )
    for shard, problems in sorted(report.repaired.items()):
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        print(f"worldgen: re-rendering damaged shard {shard}: {problems[0]}{more}", file=sys.stderr)
    for f in report.failed:
        print(f"worldgen: shard {f.shard} (scenes {', '.join(map(str, f.scenes))}) failed: {f.error}", file=sys.stderr)
        if not args.quiet:
            print(f.traceback, file=sys.stderr)
    if not args.quiet:
        repaired = f" ({len(report.repaired)} repaired)" if args.repair else ""
        print(
            f"{args.out}: {len(report.rendered)} shards rendered{repaired}, {len(report.skipped)} already finished, "
            f"{len(report.failed)} failed"
        )
    return 1 if report.failed else 0


def cmd_inspect(args) -> int:
    import numpy as np

    from worldgen.format import (
        DATASET_FILE,
        SHARDS_DIR,
        FormatError,
        load_dataset_json,
        load_manifest,
        plan_of,
        shard_name,
        verify_shard,
    )
    from worldgen.index import load_index, manifest_digest, rebuild
    from worldgen.storage import location

    root = location(args.dir)
    meta = load_dataset_json(root)
    plan = plan_of(meta, root / DATASET_FILE)  # first: a malformed plan is named by its file
    if args.reindex:
        rebuild(root, meta)
    # Listing trusts the shard index (no manifest read for the shards it lists); --verify reads every manifest.
    index = load_index(root, meta)
    counts = np.full(len(plan), -1, np.int64)
    if not args.verify:
        counts[plan.positions(index.shards)] = index.counts
    listed = int((counts >= 0).sum())  # finished by the index; the others by their manifests (all with --verify)
    finished, unfinished, damaged, samples, stale = [], [], {}, int(counts[counts >= 0].sum()), []
    indexed = dict(zip(index.shards.tolist(), index.digests.tolist())) if args.verify else {}
    for k in plan.numbers[counts < 0].tolist():
        sid = shard_name(k)
        try:
            manifest = load_manifest(root / SHARDS_DIR / sid)
        except FormatError as e:
            damaged[sid] = [str(e)]
            continue
        if k in indexed and (manifest is None or manifest_digest(manifest) != indexed[k]):
            stale.append(sid)
        if manifest is None:
            unfinished.append(sid)
        else:
            finished.append(sid)
            samples += len(manifest["samples"])
    cams = ", ".join(f"{c['name']} {c['width']}x{c['height']}" for c in meta["cameras"])
    codec = meta["spec"].get("outputs", {}).get("compression", "zip" if meta["format_version"] == 1 else "?")
    print(
        f"{meta['name']}: format v{meta['format_version']} (EXR {codec}), worldgen {meta['worldgen_version']}, "
        f"spec sha256 {meta['spec_sha256'][:12]}"
    )
    print(
        f"  shards: {listed + len(finished)}/{len(plan)} finished, {samples} samples; cameras: {cams}; "
        f"{meta['frames_per_scene']} frames/scene at {meta['fps']} fps"
    )
    print(f"  modalities: {', '.join(m['name'] for m in meta['modalities'])}")
    print(f"  classes: {', '.join(meta['class_names'])}")
    if unfinished:
        print(f"  unfinished shards: {', '.join(unfinished)} (rerun the render command to finish them)")
    if args.verify:
        for sid in finished:
            problems = verify_shard(root / SHARDS_DIR / sid)
            if problems:
                damaged[sid] = problems
    for p in (p for sid in sorted(damaged) for p in damaged[sid]):
        print(f"worldgen: bad file: {p}", file=sys.stderr)
    if args.verify:
        bad = sum(len(p) for p in damaged.values())
        print(f"  verify: {len(finished) + len(set(damaged) - set(finished))} shards checked, {bad} bad files")
    if damaged:
        print(
            f"  damaged shards: {', '.join(sorted(damaged))} (`worldgen render SPEC --out {root} --repair` "
            f"re-renders exactly these, byte-identical to the originals)"
        )
    if args.verify or args.reindex:
        print(
            f"  index: {len(index.shards)} shards listed"
            + (f", stale for {', '.join(stale)} (`worldgen inspect {root} --reindex` rewrites it)" if stale else "")
        )
    return 1 if damaged or stale else 0


def cmd_preview(args) -> int:
    from worldgen.preview import dataset_frames, spec_frames, write_contact_sheet

    source = Path(args.source)
    try:
        if source.is_dir():
            frames, labels = dataset_frames(source, args.scene, args.camera, args.frames)
        else:
            args.spec = source
            frames, labels = spec_frames(_spec(args), args.scene or 0, args.camera, args.frames)
    except ValueError as e:
        raise UsageError(str(e)) from None
    write_contact_sheet(frames, args.out, labels=labels)
    print(f"{args.out}: {len(frames)} frames ({labels[0]} ...)")
    return 0


def cmd_view(args) -> int:
    from worldgen.view import view

    try:
        result = view(
            args.source,
            scene=args.scene,
            out=args.out,
            html=args.html,
            overrides=args.set or [],
            interactive=not args.out and not args.html,
        )
    except ValueError as e:
        raise UsageError(str(e)) from None
    print(result)
    return 0


def cmd_export(args) -> int:
    from worldgen.export import export_dataset

    try:
        n = export_dataset(args.dir, args.to, args.out, cameras=args.camera, progress=not args.quiet)
    except FormatError:
        raise
    except ValueError as e:  # e.g. --camera naming a camera the dataset does not have
        raise UsageError(str(e)) from None
    if not args.quiet:
        print(f"{args.out}: {n} {args.to} items")
    return 0


def cmd_upgrade(args) -> int:
    from worldgen.upgrade import describe, upgrade_dataset

    report = upgrade_dataset(args.dir, args.compression)
    print(describe(report, Path(args.dir)))
    return 0


class UsageError(ValueError):
    pass


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="worldgen", description="Declarative synthetic datasets with exact ground truth.")
    sub = p.add_subparsers(dest="command", required=True)

    def spec_args(sp):
        sp.add_argument("spec", help="scene spec (TOML)")
        sp.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help="override a spec value, VALUE in TOML syntax (repeatable)",
        )

    r = sub.add_parser("render", help="render a spec into a sharded dataset (resumes an interrupted run)")
    spec_args(r)
    r.add_argument("--out", required=True, help="dataset folder")
    r.add_argument("--renderer", help="shorthand for --set render.renderer=NAME")
    r.add_argument("--workers", type=int, help="worker processes (default: one per core; jobs for --cluster)")
    r.add_argument("--scheduler", help="address (tcp://host:port) or scheduler file of an existing Dask cluster")
    r.add_argument("--cluster", choices=["slurm", "pbs", "sge", "lsf"], help="batch scheduler via dask-jobqueue")
    r.add_argument("--print-job-script", action="store_true", help="print the batch script --cluster would submit")
    r.add_argument(
        "--retries",
        type=int,
        default=2,
        help="retries of a shard that failed with an OSError or MemoryError (a disk, a network file "
        "system); any other error is deterministic and reported at once",
    )
    r.add_argument(
        "--repair",
        action="store_true",
        help="hash every finished shard and re-render the damaged ones "
        "(and rewrite an edited dataset.json) from this spec",
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    r.set_defaults(func=cmd_render)

    v = sub.add_parser("validate", help="check a spec (and the files it names) without rendering")
    spec_args(v)
    v.set_defaults(func=cmd_validate)

    s = sub.add_parser("schema", help="print the JSON Schema of the spec")
    s.set_defaults(func=cmd_schema)

    i = sub.add_parser("inspect", help="summarise a dataset folder; --verify checks every checksum")
    i.add_argument("dir")
    i.add_argument("--verify", action="store_true", help="recompute every checksum; check the shard index too")
    i.add_argument("--reindex", action="store_true", help="rewrite the shard index from the manifests first")
    i.set_defaults(func=cmd_inspect)

    e = sub.add_parser("export", help="rewrite a dataset as Sintel, KITTI, COCO or WebDataset (docs/FORMAT.md)")
    e.add_argument("dir", help="dataset folder or fsspec URL")
    e.add_argument("--to", required=True, choices=["sintel", "kitti", "coco", "webdataset"])
    e.add_argument("--out", required=True, help="new folder for the export, or an empty fsspec URL prefix (s3://...)")
    e.add_argument("--camera", action="append", help="export only this camera (repeatable; default: all that fit)")
    e.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    e.set_defaults(func=cmd_export)

    pv = sub.add_parser("preview", help="contact sheet PNG of a spec or a dataset folder, with sensor outputs")
    pv.add_argument("source", help="spec (TOML) or dataset folder")
    pv.add_argument("--out", required=True, help="PNG path")
    pv.add_argument("--scene", type=int, help="scene index (default: 0, or a dataset's first finished scene)")
    pv.add_argument("--camera", help="camera name or index (default: the first)")
    pv.add_argument("--frames", default="4", help="N (the first N frames), a:b or i,j,k (default 4)")
    pv.add_argument("--set", action="append", metavar="KEY=VALUE")
    pv.add_argument("--renderer", help="shorthand for --set render.renderer=NAME (specs)")
    pv.set_defaults(func=cmd_preview)

    vw = sub.add_parser(
        "view", help="3-D view of a spec's or dataset's scene: meshes, camera frustums, ToF fields, paths"
    )
    vw.add_argument("source", help="spec (TOML) or dataset folder")
    vw.add_argument("--scene", type=int, default=0)
    vw.add_argument("--out", help="write an off-screen PNG instead of opening a window")
    vw.add_argument("--html", help="write an interactive HTML page (needs pyvista's trame backend)")
    vw.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a spec value (specs)")
    vw.set_defaults(func=cmd_view)

    u = sub.add_parser("upgrade", help="rewrite a v1 or v2 dataset as format v3 in place (resumable, verified)")
    u.add_argument("dir")
    u.add_argument(
        "--compression",
        choices=sorted(COMPRESSIONS),
        help="EXR codec of the rewritten v1 shards (default none: fastest to read; docs/FORMAT.md "
        "'Compression'); a v2 dataset keeps its own",
    )
    u.set_defaults(func=cmd_upgrade)
    return p


def main(argv: list[str] | None = None) -> int:
    from worldgen.jobs import JobError
    from worldgen.spec import SpecError

    args = build_parser().parse_args(argv)
    for flag, low in (("workers", 1), ("retries", 0), ("scene", 0)):
        value = getattr(args, flag, None)
        if value is not None and value < low:
            print(f"worldgen: error: --{flag} must be >= {low}, got {value}", file=sys.stderr)
            return 1
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        return args.func(args)
    except (SpecError, FormatError, JobError, UsageError, FileExistsError) as e:
        print(f"worldgen: error: {e}", file=sys.stderr)
        return 1
    except OSError as e:  # the environment: a full disk, a read-only or missing folder, a file where a folder goes
        where = f"{e.filename}: " if e.filename else ""
        print(f"worldgen: error: {where}{e.strerror or e}", file=sys.stderr)
        return 1
    except Terminated:
        print("worldgen: terminated (SIGTERM); rerun the same command to resume", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("worldgen: interrupted; rerun the same command to resume", file=sys.stderr)
        return 128 + signal.SIGINT
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so it unwinds (and cleans up) exactly like Ctrl-C."""


def _terminate(signum, frame):
    raise Terminated()


if __name__ == "__main__":
    sys.exit(main())
