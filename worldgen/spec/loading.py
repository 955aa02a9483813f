"""Reading a spec: TOML, --set overrides, validation into one-line errors, JSON Schema.

Checking the files a spec names is a separate step after parsing: :mod:`worldgen.validate`.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from .base import SpecError
from .model import Spec

MAX_SPEC_BYTES = 2 << 20  # shipped specs are a few kB; bounds the time and memory spent rejecting a bad one

# --- loading -------------------------------------------------------------------------------------


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _key_path(loc: tuple, data: Any, missing: bool) -> tuple:
    """``loc`` as the user wrote it: without pydantic's union and discriminator tags, which are not keys."""
    out, node = [], data
    for i, part in enumerate(loc):
        if isinstance(part, int) and isinstance(node, list) and 0 <= part < len(node):
            node = node[part]
        elif isinstance(part, str) and isinstance(node, dict) and part in node:
            node = node[part]
        elif missing and isinstance(part, str) and isinstance(node, dict) and i == len(loc) - 1:
            pass  # a required key that is missing: the error is about it
        else:
            continue  # a tag ('camera' of a discriminated union, 'int' of int | str)
        out.append(part)
    return tuple(out)


def _message(err: Mapping[str, Any]) -> str:
    kind, msg = err["type"], err["msg"]
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "required key is missing"
    if isinstance(err.get("input"), bool) and kind in ("int_type", "float_type", "int_parsing", "float_parsing"):
        return f"expected a number, got a boolean ({str(err['input']).lower()})"
    msg = re.sub(r"^(Value error|Assertion failed), ", "", msg)
    if kind not in ("value_error", "assertion_error") and "input" in err and not isinstance(err["input"], dict):
        msg += f" (got {err['input']!r})"
    return msg


def format_validation_error(exc: ValidationError, source: str, data: Any = None) -> str:
    err = exc.errors(include_url=False)[0]
    loc = err["loc"] if data is None else _key_path(err["loc"], data, err["type"] == "missing")
    where = _loc(loc) or "spec"
    n = exc.error_count()
    more = f" (and {n - 1} more)" if n > 1 else ""
    return f"{source}: {where}: {_message(err)}{more}"


def parse_override(item: str) -> tuple[list[str | int], Any]:
    """``a.b[0].c=VALUE`` -> (path, value); VALUE is TOML (a bare word is taken as a string)."""
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SpecError(f"--set {item!r}: expected KEY=VALUE")
    path: list[str | int] = []
    for part in key.split("."):
        m = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)", part)
        if not m:
            raise SpecError(f"--set {key}: not a key path (expected e.g. camera.resolution or objects[0].scale)")
        path.append(m.group(1))
        path += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z0-9_.:/+-]+", raw.strip()):
            value = raw.strip()
        else:
            raise SpecError(f"--set {key}: value {raw[:40]!r} is not valid TOML") from None
    except RecursionError:
        raise SpecError(f"--set {key}: value is nested too deeply") from None
    return path, value


def apply_override(data: dict, path: list[str | int], value: Any) -> None:
    node: Any = data
    for i, part in enumerate(path[:-1]):
        nxt = path[i + 1]
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                raise SpecError(f"--set {_loc(tuple(path))}: index {part} is out of range")
            node = node[part]
            continue
        if not isinstance(node, dict):
            raise SpecError(f"--set {_loc(tuple(path))}: {_loc(tuple(path[:i]))} is not a table")
        node = node.setdefault(part, [] if isinstance(nxt, int) else {})
    last = path[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise SpecError(f"--set {_loc(tuple(path))}: index {last} is out of range")
        node[last] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise SpecError(f"--set {_loc(tuple(path))}: {_loc(tuple(path[:-1]))} is not a table")


def read_toml(path: Path) -> dict:
    """The spec file as data; a UTF-8 byte-order mark is accepted (as editors on Windows write one)."""
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_SPEC_BYTES + 1)
        if len(raw) > MAX_SPEC_BYTES:
            raise SpecError(
                f"{path}: larger than {MAX_SPEC_BYTES >> 20} MiB; a spec describes a dataset, put bulk "
                f"data in the files it names"
            )
        text = raw.decode("utf-8-sig")
    except FileNotFoundError:
        raise SpecError(f"{path}: no such spec file") from None
    except IsADirectoryError:
        raise SpecError(f"{path}: is a folder, not a spec file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SpecError(f"{path}: cannot read spec: {e}") from None
    return _parse_toml(text, str(path))


def _parse_toml(text: str, where: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        m = re.search(r"^(.*) \(at line (\d+), column (\d+)\)$", str(e))
        at, msg = (f"{m.group(2)}:{m.group(3)}", m.group(1)) if m else ("", str(e))
        raise SpecError(f"{where}:{at}: invalid TOML: {msg}") from None
    except RecursionError:
        raise SpecError(f"{where}: invalid TOML: arrays or tables nested too deeply") from None


def _absolutise(data: dict, base: Path) -> None:
    """Make file paths in the raw spec absolute, relative to the spec's folder, so any worker finds them."""

    def fix(source: Any) -> Any:
        if not isinstance(source, str):
            return source
        prefix, sep, rest = source.partition(":")
        if sep and prefix in ("primitive", "pyvista", "library"):
            return source
        if sep and prefix in ("list", "shapenet", "gso"):
            return f"{prefix}:{(base / rest).resolve()}"
        return str((base / source).resolve())

    pile = data.get("generator", {}).get("pile") if isinstance(data.get("generator"), dict) else None
    if isinstance(pile, dict) and isinstance(pile.get("assets"), list):
        pile["assets"] = [fix(s) for s in pile["assets"]]
    frag = data.get("generator", {}).get("fragmentation") if isinstance(data.get("generator"), dict) else None
    if isinstance(frag, dict) and isinstance(frag.get("targets"), list):
        frag["targets"] = [fix(s) for s in frag["targets"]]
    if isinstance(frag, dict) and isinstance(frag.get("projectile"), dict) and "mesh" in frag["projectile"]:
        frag["projectile"]["mesh"] = fix(frag["projectile"]["mesh"])
    city = data.get("generator", {}).get("city") if isinstance(data.get("generator"), dict) else None
    if isinstance(city, dict) and isinstance(city.get("osm"), str) and not city["osm"].startswith("pyrosm:"):
        city["osm"] = str((base / city["osm"]).resolve())
    gap = data.get("generator", {}).get("gap") if isinstance(data.get("generator"), dict) else None
    for hole in gap.get("holes", []) if isinstance(gap, dict) and isinstance(gap.get("holes"), list) else []:
        if isinstance(hole, dict) and isinstance(hole.get("mask"), str):
            hole["mask"] = str((base / hole["mask"]).resolve())
    dodge = data.get("generator", {}).get("dodge") if isinstance(data.get("generator"), dict) else None
    for throw in dodge.get("throws", []) if isinstance(dodge, dict) and isinstance(dodge.get("throws"), list) else []:
        if (
            isinstance(throw, dict)
            and isinstance(throw.get("object"), str)
            and throw["object"] not in ("ball", "car", "airplane", "quadrotor")
        ):
            throw["object"] = fix(throw["object"])
    cyc = data.get("render", {}).get("cycles") if isinstance(data.get("render"), dict) else None
    for table, key in (("lighting", "hdri"), ("materials", "photo_folder")):
        sub = cyc.get(table) if isinstance(cyc, dict) else None
        if isinstance(sub, dict) and isinstance(sub.get(key), str):
            sub[key] = str((base / sub[key]).resolve())
    for obj in data.get("objects", []) if isinstance(data.get("objects"), list) else []:
        if isinstance(obj, dict):
            obj["mesh"] = fix(obj.get("mesh"))
            mat = obj.get("material")
            if isinstance(mat, dict) and isinstance(mat.get("texture"), str):
                mat["texture"] = str((base / mat["texture"]).resolve())


def validate_data(data: dict, source: str) -> Spec:
    try:
        return Spec.model_validate(data)
    except ValidationError as e:
        raise SpecError(format_validation_error(e, source, data)) from None


def load_spec(path: str | Path, overrides: Sequence[str] = ()) -> Spec:
    """Read, override and validate a spec. Referenced files (assets, masks, OSM) are checked afterwards, by
    :func:`worldgen.validate.check_spec_files` (the CLI does both: :func:`worldgen.validate.load_checked_spec`)."""
    path = Path(path)
    data = read_toml(path)
    for item in overrides:
        apply_override(data, *parse_override(item))
    _absolutise(data, path.resolve().parent)
    return validate_data(data, str(path))


def json_schema() -> dict:
    schema = Spec.model_json_schema()
    schema["title"] = "WorldGen scene spec"
    return schema
