"""The ``worldgen`` command: render, validate, schema, inspect, preview, upgrade.

User errors print one line ``worldgen: error: ...`` and exit 1, having written nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from worldgen.format import COMPRESSIONS, FormatError


def _spec(args, check_files: bool = True):
    from worldgen.spec import load_spec

    overrides = list(args.set or [])
    if getattr(args, "renderer", None):
        overrides.append(f'render.renderer="{args.renderer}"')
    return load_spec(args.spec, overrides, check_files=check_files)


def cmd_validate(args) -> int:
    spec = _spec(args)
    n = spec.dataset.scenes * spec.dataset.frames
    print(f"{args.spec}: ok ({spec.dataset.name}: {spec.dataset.scenes} scenes x {spec.dataset.frames} frames = "
          f"{n} samples, generator {spec.generator.kind}, renderer {spec.render.renderer})")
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
    report = render_dataset(spec, args.out, workers=args.workers, scheduler=args.scheduler, cluster=args.cluster,
                            retries=args.retries, progress=not args.quiet)
    for f in report.failed:
        print(f"worldgen: shard {f.shard} (scenes {', '.join(map(str, f.scenes))}) failed after "
              f"{args.retries} retries: {f.error}", file=sys.stderr)
        if not args.quiet:
            print(f.traceback, file=sys.stderr)
    if not args.quiet:
        print(f"{args.out}: {len(report.rendered)} shards rendered, {len(report.skipped)} already finished, "
              f"{len(report.failed)} failed")
    return 1 if report.failed else 0


def cmd_inspect(args) -> int:
    from worldgen.format import SHARDS_DIR, load_dataset_json, load_manifest, verify_shard

    root = Path(args.dir)
    meta = load_dataset_json(root)
    finished, unfinished, samples = [], [], 0
    for entry in meta["shards"]:
        manifest = load_manifest(root / SHARDS_DIR / entry["id"])
        if manifest is None:
            unfinished.append(entry["id"])
        else:
            finished.append(entry["id"])
            samples += len(manifest["samples"])
    cams = ", ".join(f"{c['name']} {c['width']}x{c['height']}" for c in meta["cameras"])
    codec = meta["spec"].get("outputs", {}).get("compression", "zip" if meta["format_version"] == 1 else "?")
    print(f"{meta['name']}: format v{meta['format_version']} (EXR {codec}), worldgen {meta['worldgen_version']}, "
          f"spec sha256 {meta['spec_sha256'][:12]}")
    print(f"  shards: {len(finished)}/{len(meta['shards'])} finished, {samples} samples; cameras: {cams}; "
          f"{meta['frames_per_scene']} frames/scene at {meta['fps']} fps")
    print(f"  modalities: {', '.join(m['name'] for m in meta['modalities'])}")
    print(f"  classes: {', '.join(meta['class_names'])}")
    if unfinished:
        print(f"  unfinished shards: {', '.join(unfinished)} (rerun the render command to finish them)")
    if not args.verify:
        return 0
    problems = [p for sid in finished for p in verify_shard(root / SHARDS_DIR / sid)]
    for p in problems:
        print(f"worldgen: bad file: {p}", file=sys.stderr)
    print(f"  verify: {len(finished)} shards checked, {len(problems)} bad files")
    return 1 if problems else 0


def cmd_preview(args) -> int:
    import numpy as np

    from worldgen.preview import write_contact_sheet

    source = Path(args.source)
    frames: list[dict[str, np.ndarray]] = []
    if source.is_dir():
        from worldgen.data import WorldGenDataset
        from worldgen.format import load_dataset_json

        names = [m["name"] for m in load_dataset_json(source)["modalities"]]
        wanted = [m for m in ("rgb", "depth", "flow_fw", "flow_fw_valid", "normals", "instance") if m in names]
        ds = WorldGenDataset(source, wanted)
        for i in range(min(args.frames, len(ds))):
            s = ds[i]
            frames.append({k: _chw_to_hwc(s[k].numpy()) for k in wanted})
    else:
        from worldgen.generators import generate_scene
        from worldgen.renderers import make_renderer

        args.spec = source
        spec = _spec(args)
        scene = generate_scene(spec, 0)
        outs = make_renderer(spec).render(scene, 0, {"rgb", "depth", "flow_fw", "normals", "instance"})
        frames = outs[: args.frames]
    write_contact_sheet(frames, args.out)
    print(f"{args.out}: {len(frames)} frames")
    return 0


def cmd_upgrade(args) -> int:
    from worldgen.upgrade import describe, upgrade_dataset

    report = upgrade_dataset(args.dir, args.compression)
    print(describe(report, Path(args.dir)))
    return 0


def _chw_to_hwc(a):
    return a[0] if a.shape[0] == 1 else a.transpose(1, 2, 0)


class UsageError(ValueError):
    pass


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="worldgen", description="Declarative synthetic datasets with exact ground truth.")
    sub = p.add_subparsers(dest="command", required=True)

    def spec_args(sp):
        sp.add_argument("spec", help="scene spec (TOML)")
        sp.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override a spec value, VALUE in TOML syntax (repeatable)")

    r = sub.add_parser("render", help="render a spec into a sharded dataset (resumes an interrupted run)")
    spec_args(r)
    r.add_argument("--out", required=True, help="dataset folder")
    r.add_argument("--renderer", help="shorthand for --set render.renderer=NAME")
    r.add_argument("--workers", type=int, help="worker processes (default: one per core; jobs for --cluster)")
    r.add_argument("--scheduler", help="address (tcp://host:port) or scheduler file of an existing Dask cluster")
    r.add_argument("--cluster", choices=["slurm", "pbs", "sge", "lsf"], help="batch scheduler via dask-jobqueue")
    r.add_argument("--print-job-script", action="store_true", help="print the batch script --cluster would submit")
    r.add_argument("--retries", type=int, default=2, help="retries of a failed shard before it is reported")
    r.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    r.set_defaults(func=cmd_render)

    v = sub.add_parser("validate", help="check a spec (and the files it names) without rendering")
    spec_args(v)
    v.set_defaults(func=cmd_validate)

    s = sub.add_parser("schema", help="print the JSON Schema of the spec")
    s.set_defaults(func=cmd_schema)

    i = sub.add_parser("inspect", help="summarise a dataset folder; --verify checks every checksum")
    i.add_argument("dir")
    i.add_argument("--verify", action="store_true")
    i.set_defaults(func=cmd_inspect)

    pv = sub.add_parser("preview", help="contact sheet PNG of a spec (scene 0) or a dataset folder")
    pv.add_argument("source", help="spec (TOML) or dataset folder")
    pv.add_argument("--out", required=True, help="PNG path")
    pv.add_argument("--frames", type=int, default=4)
    pv.add_argument("--set", action="append", metavar="KEY=VALUE")
    pv.set_defaults(func=cmd_preview)

    u = sub.add_parser("upgrade", help="rewrite a shard-format v1 dataset as v2 in place (resumable, verified)")
    u.add_argument("dir")
    u.add_argument("--compression", default="none", choices=sorted(COMPRESSIONS),
                   help="EXR codec of the v2 files (default none: fastest to read; docs/FORMAT.md 'Compression')")
    u.set_defaults(func=cmd_upgrade)
    return p


def main(argv: list[str] | None = None) -> int:
    from worldgen.jobs import JobError
    from worldgen.spec import SpecError

    args = build_parser().parse_args(argv)
    for flag, low in (("workers", 1), ("retries", 0), ("frames", 1)):
        value = getattr(args, flag, None)
        if value is not None and value < low:
            print(f"worldgen: error: --{flag} must be >= {low}, got {value}", file=sys.stderr)
            return 1
    try:
        return args.func(args)
    except (SpecError, FormatError, JobError, UsageError, FileExistsError) as e:
        print(f"worldgen: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("worldgen: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
