"""Hostile input: every one is refused with exit 1, one line naming the key or file, and nothing on disk.

The numeric table is generated from the spec schema: every int/float field (plain, randomisable or
inside a tuple) of every table the shipped specs use, plus the optional tables they leave out, gets
NaN, +-inf and a boolean (integers: a boolean, NaN and 2**63). A field added to any spec model
is covered without editing this file.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from conftest import SPECS, TINY
from pydantic import BaseModel

from worldgen.cli.main import main
from worldgen.spec import load_spec

PY = sys.executable
# pile first: a field shared by several specs is tried where its table is live
SPEC_FILES = sorted(SPECS.glob("*.toml"), key=lambda p: (p.name != "pile.toml", p.name))


def _kind(schema: dict, defs: dict):
    """'number' / 'integer' for a numeric field, ('item', kind) for a list or tuple of them, else None."""
    if "$ref" in schema:
        return _kind(defs[schema["$ref"].split("/")[-1]], defs)
    if "enum" in schema or "const" in schema:
        return None  # a Literal of numbers (e.g. ToF zones 4 or 8): a choice, not a quantity
    if "anyOf" in schema:
        kinds = {_kind(s, defs) for s in schema["anyOf"]} - {None}
        return "number" if "number" in kinds else "integer" if "integer" in kinds else None
    if schema.get("type") in ("number", "integer"):
        return schema["type"]
    if schema.get("type") == "array":
        items = schema.get("prefixItems") or ([schema["items"]] if isinstance(schema.get("items"), dict) else [])
        k = _kind(items[0], defs) if items else None
        return ("item", k) if isinstance(k, str) else None
    return None


def _default_model(annotation):
    """An instance of the model class in ``Optional[Model]``, if it can be built from its defaults."""
    for arg in getattr(annotation, "__args__", ()):
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            try:
                return arg()
            except ValueError:
                return None
    return None


def numeric_leaves(model: BaseModel, path: str = ""):
    """(key path, kind, current value, 'Class.field') for every numeric field reachable from ``model``."""
    schema = type(model).model_json_schema()
    props, defs = schema["properties"], schema.get("$defs", {})
    for name, info in type(model).model_fields.items():
        value = getattr(model, name)
        key = f"{path}.{name}" if path else name
        if value is None and _default_model(info.annotation) is not None:
            value = _default_model(info.annotation)  # an optional table the spec leaves out
        if isinstance(value, BaseModel):
            yield from numeric_leaves(value, key)
        elif isinstance(value, (list, tuple)) and value and isinstance(value[0], BaseModel):
            for i, v in enumerate(value):
                yield from numeric_leaves(v, f"{key}[{i}]")
        elif (kind := _kind(props[name], defs)) is not None:
            yield key, kind, value, f"{type(model).__name__}.{name}"


def _toml(v) -> str:
    if isinstance(v, dict):  # a distribution
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return str(v).lower() if isinstance(v, bool) else repr(v)


def _plain(v):
    return v.dump() if hasattr(v, "dump") else v


BOOL = ("expected a number, got a boolean (true)",)
EXPECT = {  # (field kind, hostile TOML value) -> what the one-line error says (any of)
    ("number", "nan"): ("finite number, got nan", "finite number (got nan)"),
    ("number", "inf"): ("finite number, got inf", "finite number (got inf)"),
    ("number", "-inf"): ("finite number, got -inf", "finite number (got -inf)"),
    ("number", "true"): BOOL,
    ("integer", "true"): BOOL,
    ("integer", "nan"): ("Input should be a valid integer (got nan)", "expected an integer, { int = [a, b] }"),
    ("integer", str(2**63)): ("Input should be less than or equal to", "must be a 64-bit integer, got 9223372036"),
}
HOSTILE = {kind: [bad for k, bad in EXPECT if k == kind] for kind in ("number", "integer")}


def generated_cases():
    """One case per (spec model field, hostile value), each tried in the first shipped spec that has the field."""
    seen: dict[str, tuple] = {}
    for spec_file in SPEC_FILES:
        spec = load_spec(spec_file)
        for key, kind, value, field in numeric_leaves(spec):
            parts = key.split(".")
            if parts[0] == "generator" and len(parts) > 2 and parts[1].split("[")[0] != spec.generator.kind:
                continue  # another generator's table: tried in a spec of that kind, where it is live
            seen.setdefault(field, (spec_file, key, kind, value))
    cases = []
    for field, (spec_file, key, kind, value) in sorted(seen.items()):
        if isinstance(kind, tuple):  # a list or tuple: replace its first item, keep the rest
            items = [_plain(x) for x in value] if value else [0, 0]
            for bad in HOSTILE[kind[1]]:
                rest = ", ".join(_toml(x) for x in items[1:])
                cases.append((field, spec_file, f"{key}=[{bad}, {rest}]", f"{key}[0]", kind[1], bad))
        else:
            for bad in HOSTILE[kind]:
                cases.append((field, spec_file, f"{key}={bad}", key, kind, bad))
    return cases


CASES = generated_cases()


def test_table_is_large_and_covers_every_part_of_the_spec():
    fields = {c[0] for c in CASES}
    assert len(CASES) >= 60 and len(fields) >= 100, (len(CASES), len(fields))
    for table in (
        "DatasetSpec",
        "CameraSpec",
        "OrbitMotion",
        "PileSpec",
        "PhysicsSpec",
        "LightSpec",
        "CyclesSpec",
        "CitySpec",
        "FragmentationSpec",
        "ProjectileSpec",
        "TofSensor",
        "LensSpec",
        "EventSpec",
        "ObjectSpec",
        "FlyThroughMotion",
    ):
        assert any(f.startswith(table + ".") for f in fields), table


@pytest.mark.parametrize("field,spec_file,override,key,kind,bad", CASES, ids=[f"{c[0]}={c[5]}" for c in CASES])
def test_hostile_number_is_refused(field, spec_file, override, key, kind, bad, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["render", str(spec_file), "--out", str(out), "--quiet", "--set", override]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"worldgen: error: {spec_file}: {key}: "), err
    assert any(e in err for e in EXPECT[(kind, bad)]), err
    assert not out.exists()


def _run(*args, **kw):
    return subprocess.run(
        [PY, "-m", "worldgen.cli.main", *map(str, args)], capture_output=True, text=True, timeout=120, **kw
    )


def _one_line(r, *needles):
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("worldgen: error: "), r.stderr
    assert "Traceback" not in r.stderr
    for n in needles:
        assert n in r.stderr, r.stderr


@pytest.fixture
def tiny(tmp_path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(textwrap.dedent(TINY))
    return path


def test_in_a_real_process_no_traceback(tiny, tmp_path):
    out = tmp_path / "out"
    _one_line(
        _run("render", tiny, "--out", out, "--set", "camera.orbit.radius=nan", "--set", "camera.fov=true"),
        "camera.fov: expected a number, got a boolean (true) (and 1 more)",
    )
    _one_line(
        _run("render", tiny, "--out", out, "--set", "dataset.scenes=1000000000000"),
        "dataset.scenes: Input should be less than or equal to 1000000 (got 1000000000000)",
    )
    assert not out.exists()


BAD_SPECS = [
    ("generator.pile.size={uniform=[0.1, inf]}", "generator.pile.size: { uniform = ... } needs a list of two finite"),
    ("generator.pile.size={normal=[nan, 1]}", "generator.pile.size: { normal = ... } needs a list of two finite"),
    ("generator.pile.count={int=[1, 99999999999999999999]}", "generator.pile.count: { int = ... } needs a list of two"),
    ("generator.pile.count={choice=[2, true]}", "generator.pile.count: { choice = [...] } needs"),
    ("generator.pile.physics.gravity=nan", "generator.pile.physics.gravity: Input should be a finite number"),
    ("dataset.fps=inf", "dataset.fps: Input should be a finite number"),
    ("dataset.frames=2.0", "dataset.frames: Input should be a valid integer"),
    ("dataset.scenes=1000001", "dataset.scenes: Input should be less than or equal to 1000000"),
    ("dataset.frames=10001", "dataset.frames: Input should be less than or equal to 10000"),
    ("camera.resolution=[16384, 16384]", "camera: resolution 16384x16384 is 268 Mpx"),
    ("camera.resolution=[true, 48]", "camera.resolution[0]: expected a number, got a boolean"),
    ("render.cycles.fast_gi=1", "render.cycles.fast_gi: Input should be a valid boolean"),
]


@pytest.mark.parametrize("override,needle", BAD_SPECS, ids=[b[0] for b in BAD_SPECS])
def test_bad_values_and_absurd_sizes(tiny, tmp_path, capsys, override, needle):
    out = tmp_path / "out"
    code = main(["render", str(tiny), "--out", str(out), "--quiet", "--set", override])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1 and needle in err, err
    assert not out.exists()


def test_shard_sample_bound(tiny, capsys, tmp_path):
    assert (
        main(
            [
                "validate",
                str(tiny),
                "--set",
                "dataset.scenes=20",
                "--set",
                "dataset.frames=10000",
                "--set",
                "dataset.scenes_per_shard=20",
            ]
        )
        == 1
    )
    assert "holds 200000 samples, more than 100000: lower scenes_per_shard" in capsys.readouterr().err


def test_tof_range_overflow(capsys):
    rig = SPECS / "rig.toml"
    assert main(["validate", str(rig), "--set", "sensors[4].max_range=inf"]) == 1
    assert "sensors[4].max_range: Input should be a finite number (got inf)" in capsys.readouterr().err
    assert (
        main(["validate", str(rig), "--set", "sensors[4].max_range=1e300", "--set", "sensors[4].bin_width=1e-300"]) == 1
    )
    assert "sensors[4]: max_range / bin_width = inf histogram bins, more than 65536" in capsys.readouterr().err


def test_utf8_bom_is_accepted(tiny, capsys):
    tiny.write_bytes(b"\xef\xbb\xbf" + tiny.read_bytes())
    assert main(["validate", str(tiny)]) == 0
    assert "ok (tiny: 3 scenes" in capsys.readouterr().out


def test_deep_nesting_is_one_line(tiny, tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text(tiny.read_text() + "\n[extra]\na = " + "[" * 100_000 + "]" * 100_000 + "\n")
    _one_line(_run("validate", deep), f"{deep}: invalid TOML: arrays or tables nested too deeply")
    _one_line(
        _run("validate", tiny, "--set", "camera.fov=" + "[" * 50_000 + "]" * 50_000),  # argv: < 128 kB
        "--set camera.fov: value is nested too deeply",
    )


def test_50_mb_of_unknown_keys_is_refused_at_once(tiny, tmp_path, capsys):
    big = tmp_path / "big.toml"
    line = "".join(f"k{i} = 1\n" for i in range(100_000))
    with open(big, "w") as f:
        f.write(tiny.read_text() + "\n[junk]\n")
        for _ in range(50 << 20 // len(line) + 1):
            f.write(line)
    assert big.stat().st_size > 50 << 20
    assert main(["validate", str(big)]) == 1
    assert f"{big}: larger than 2 MiB" in capsys.readouterr().err


def test_unknown_keys_below_the_size_limit(tiny, tmp_path, capsys):
    junk = tmp_path / "junk.toml"
    keys = "".join(f"k{i} = 1\n" for i in range(50_000))
    junk.write_text(tiny.read_text().replace("[camera]\n", "[camera]\n" + keys))
    assert main(["validate", str(junk)]) == 1
    assert "camera.k0: unknown key (and 49999 more)" in capsys.readouterr().err


def test_spec_is_a_folder(tmp_path, capsys):
    assert main(["validate", str(tmp_path)]) == 1
    assert f"{tmp_path}: is a folder, not a spec file" in capsys.readouterr().err


def test_out_below_a_regular_file(tiny, tmp_path):
    (tmp_path / "file").write_text("x")
    _one_line(_run("render", tiny, "--out", tmp_path / "file" / "out"), f"{tmp_path / 'file' / 'out'}: Not a directory")
    _one_line(_run("render", tiny, "--out", tmp_path / "file"), f"{tmp_path / 'file'}: exists and is not a folder")
    assert (tmp_path / "file").read_text() == "x"


def test_out_on_an_absent_filesystem(tiny):
    _one_line(_run("render", tiny, "--out", "/proc/self/no-such-fs/out"), "/no-such-fs: No such file or directory")


def _unshare_ok() -> bool:
    try:
        return subprocess.run(["unshare", "-r", "-m", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


needs_unshare = pytest.mark.skipif(not _unshare_ok(), reason="needs unshare -r -m (user + mount namespaces)")


@needs_unshare
def test_out_on_a_read_only_filesystem(tiny, tmp_path):
    mnt = tmp_path / "ro"
    mnt.mkdir()
    script = f"mount -t tmpfs -o ro,size=1m none {mnt} && exec {PY} -m worldgen.cli.main render {tiny} --out {mnt}/out"
    r = subprocess.run(
        ["unshare", "-r", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=120, env=dict(os.environ)
    )
    _one_line(r, f"{mnt}/out: Read-only file system")
