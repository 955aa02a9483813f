"""The declarative scene spec: TOML in, validated typed models out.

Every table rejects unknown keys; every error becomes one :class:`SpecError` line naming the
key path (``camera.orbit.radius``) or, for TOML syntax errors, the file, line and column.
A table that selects a variant (``generator.kind``, ``camera.motion``) takes that variant's
parameters from the sub-table of the same name (``[generator.pile]``, ``[camera.orbit]``).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .randomness import IntNum, Num


class SpecError(ValueError):
    """A spec problem the user can fix; ``str()`` is a single line."""


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


Vec3 = tuple[Num(), Num(), Num()]
Unit = Num(ge=0.0, le=1.0)


class DatasetSpec(Strict):
    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", description="dataset name (letters, digits, _ . -)")
    seed: int = Field(ge=0, lt=2**63, description="master seed; scene i draws from (seed, i) alone")
    scenes: int = Field(ge=1, description="number of scenes")
    frames: int = Field(ge=1, description="frames per scene")
    fps: float = Field(24.0, gt=0, description="frames per second of the recorded sequence")
    scenes_per_shard: int = Field(1, ge=1, description="scenes written into one shard (the unit of resume)")


class PhysicsSpec(Strict):
    gravity: float = Field(-9.81, description="acceleration along world z, m/s^2")
    timestep: float = Field(1 / 240, gt=0, le=0.1, description="Bullet step, s; must divide 1/fps")
    substeps: int = Field(1, ge=1, le=100)
    warmup: float = Field(0.0, ge=0, description="seconds simulated before the first recorded frame")
    friction: Num(ge=0.0) = 0.5
    restitution: Unit = 0.2
    density: Num(gt=0.0) = 500.0  # kg/m^3; mass = density x convex-hull volume


class PileSpec(Strict):
    count: IntNum(ge=1, le=500) = {"int": [4, 8]}
    assets: list[str] = Field(
        default=["primitive:cube", "primitive:sphere", "primitive:cylinder", "pyvista:ant"],
        min_length=1,
        description="asset sources: primitive:NAME, pyvista:NAME, list:PATH (asset list file) or a mesh path",
    )
    size: Num(gt=0.0) = {"uniform": [0.15, 0.35]}
    drop_height: Num(ge=0.0) = {"uniform": [0.4, 1.5]}
    spread: Num(ge=0.0) = 0.5
    ground_size: float = Field(8.0, gt=0)
    ground_color: tuple[Unit, Unit, Unit] = (0.45, 0.42, 0.38)
    physics: PhysicsSpec = PhysicsSpec()


class GeneratorSpec(Strict):
    kind: Literal["pile"]
    pile: PileSpec = PileSpec()


class MaterialSpec(Strict):
    color: tuple[Unit, Unit, Unit] = (0.8, 0.8, 0.8)
    roughness: Unit = 0.5
    metallic: Unit = 0.0
    texture: str | None = None


class ObjectSpec(Strict):
    name: str = Field(min_length=1)
    mesh: str = Field(description="primitive:NAME, pyvista:NAME or a mesh file path")
    position: Vec3 = (0.0, 0.0, 0.0)
    rotation: Vec3 = Field((0.0, 0.0, 0.0), description="XYZ Euler angles, degrees")
    scale: Num(gt=0.0) = 1.0
    material: MaterialSpec = MaterialSpec()
    dynamic: bool = False
    class_name: str | None = Field(None, description="semantic class; defaults to the asset's category")
    mass: Num(gt=0.0) | None = None


class StaticMotion(Strict):
    position: Vec3 = (3.0, 0.0, 1.5)
    look_at: Vec3 = (0.0, 0.0, 0.0)


class OrbitMotion(Strict):
    radius: Num(gt=0.0) = 3.0
    height: Num() = 1.5
    target: Vec3 = (0.0, 0.0, 0.2)
    start_angle: Num() = 0.0  # degrees
    degrees_per_second: Num() = 20.0


class FlyThroughMotion(Strict):
    start: Vec3 = (-3.0, -3.0, 1.5)
    end: Vec3 = (3.0, 3.0, 1.5)
    look_at: Vec3 | None = Field(None, description="fixed target; default: look along the direction of travel")


class HoverMotion(Strict):
    position: Vec3 = (2.5, 0.0, 1.5)
    look_at: Vec3 = (0.0, 0.0, 0.0)
    jitter: Num(ge=0.0) = 0.01  # metres, per-frame Gaussian position noise (sigma)
    look_jitter: Num(ge=0.0) = 0.01  # metres, per-frame Gaussian noise on the target


class Keyframe(Strict):
    frame: int = Field(ge=0)
    position: Vec3
    look_at: Vec3


class KeyframeMotion(Strict):
    interpolation: Literal["linear", "bezier"] = "linear"
    points: list[Keyframe] = Field(min_length=1)

    @model_validator(mode="after")
    def _increasing(self):
        frames = [k.frame for k in self.points]
        if any(b <= a for a, b in zip(frames, frames[1:])):
            raise ValueError(f"keyframe frames must be strictly increasing, got {frames}")
        return self


Motion = Literal["static", "orbit", "fly_through", "hover", "keyframes"]


class CameraSpec(Strict):
    resolution: list[int] = Field([320, 240], min_length=2, max_length=2, description="[W, H] in pixels")
    fov: float | None = Field(None, gt=0, lt=180, description="horizontal field of view, degrees (default 60)")
    fx: float | None = Field(None, gt=0)
    fy: float | None = Field(None, gt=0)
    cx: float | None = None
    cy: float | None = None
    motion: Motion = "orbit"
    static: StaticMotion | None = None
    orbit: OrbitMotion | None = None
    fly_through: FlyThroughMotion | None = None
    hover: HoverMotion | None = None
    keyframes: KeyframeMotion | None = None

    @model_validator(mode="after")
    def _check(self):
        w, h = self.resolution
        if not (1 <= w <= 16384 and 1 <= h <= 16384):
            raise ValueError(f"resolution must be [W, H] with 1 <= W, H <= 16384, got {list(self.resolution)}")
        explicit = [k for k in ("fx", "fy", "cx", "cy") if getattr(self, k) is not None]
        if explicit and self.fov is not None:
            raise ValueError("give either fov or fx/fy/cx/cy, not both")
        if explicit and len(explicit) != 4:
            missing = sorted({"fx", "fy", "cx", "cy"} - set(explicit))
            raise ValueError(f"fx/fy/cx/cy must be given together (missing {', '.join(missing)})")
        for name in ("static", "orbit", "fly_through", "hover", "keyframes"):
            if name != self.motion and getattr(self, name) is not None:
                raise ValueError(f"[camera.{name}] is given but camera.motion is {self.motion!r}")
        if self.motion == "keyframes" and self.keyframes is None:
            raise ValueError("camera.motion = 'keyframes' needs a [camera.keyframes] table with points")
        return self

    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels."""
        w, h = self.resolution
        if self.fx is not None:
            return self.fx, self.fy, self.cx, self.cy
        fov = 60.0 if self.fov is None else self.fov
        f = (w / 2) / math.tan(math.radians(fov) / 2)
        return f, f, w / 2, h / 2

    def motion_params(self):
        defaults = {"static": StaticMotion, "orbit": OrbitMotion, "fly_through": FlyThroughMotion,
                    "hover": HoverMotion}
        params = getattr(self, self.motion)
        return params if params is not None else defaults[self.motion]()


class LightSpec(Strict):
    elevation: Num(ge=-90.0, le=90.0) = {"uniform": [35.0, 70.0]}  # sun elevation, degrees
    azimuth: Num() = {"uniform": [0.0, 360.0]}  # degrees, counter-clockwise from +x
    power: Num(ge=0.0) = 3.0
    color: tuple[Unit, Unit, Unit] = (1.0, 0.97, 0.92)


class RenderSpec(Strict):
    renderer: Literal["raycast"] = "raycast"
    background: tuple[Unit, Unit, Unit] = (0.05, 0.05, 0.08)


class OutputsSpec(Strict):
    rgb: bool = True
    depth: bool = True
    normals: bool = True
    instance: bool = True
    semantic: bool = True
    flow_fw: bool = True
    flow_bw: bool = True
    boundary: bool = True
    boundary_depth_jump: float = Field(0.05, gt=0, description="relative depth step that marks a boundary")

    def modalities(self) -> list[str]:
        names = ("rgb", "depth", "normals", "instance", "semantic", "flow_fw", "flow_bw", "boundary")
        return [n for n in names if getattr(self, n)]


class Spec(Strict):
    dataset: DatasetSpec
    generator: GeneratorSpec
    objects: list[ObjectSpec] = []
    camera: CameraSpec = CameraSpec()
    light: LightSpec = LightSpec()
    render: RenderSpec = RenderSpec()
    outputs: OutputsSpec = OutputsSpec()

    @model_validator(mode="after")
    def _check(self):
        if not self.outputs.modalities():
            raise ValueError("outputs: every modality is switched off")
        phys = self.generator.pile.physics
        for what, seconds in (("1/fps", 1 / self.dataset.fps), ("warmup", phys.warmup)):
            steps = seconds / phys.timestep
            if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
                raise ValueError(f"generator.pile.physics.timestep: {phys.timestep} s does not divide "
                                 f"{what} = {seconds} s into whole steps")
        names = [o.name for o in self.objects]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"objects: duplicate names {dupes}")
        return self

    def sha256(self) -> str:
        """Hash of the canonical JSON form: equal specs give equal hashes, whatever their TOML layout."""
        return hashlib.sha256(canonical_json(self.model_dump(mode="json")).encode()).hexdigest()


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


# --- loading -------------------------------------------------------------------------------------


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _message(err: dict) -> str:
    kind, msg = err["type"], err["msg"]
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "required key is missing"
    msg = re.sub(r"^(Value error|Assertion failed), ", "", msg)
    if kind not in ("value_error", "assertion_error") and "input" in err and not isinstance(err["input"], dict):
        msg += f" (got {err['input']!r})"
    return msg


def format_validation_error(exc: ValidationError, source: str) -> str:
    errors = exc.errors()
    err = errors[0]
    where = _loc(err["loc"]) or "spec"
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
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
            raise SpecError(f"--set {key}: value {raw!r} is not valid TOML") from None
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
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(f"{path}: no such spec file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SpecError(f"{path}: cannot read spec: {e}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        m = re.search(r"^(.*) \(at line (\d+), column (\d+)\)$", str(e))
        where, msg = (f"{m.group(2)}:{m.group(3)}", m.group(1)) if m else ("", str(e))
        raise SpecError(f"{path}:{where}: invalid TOML: {msg}") from None


def _absolutise(data: dict, base: Path) -> None:
    """Make file paths in the raw spec absolute, relative to the spec's folder, so any worker finds them."""

    def fix(source: Any) -> Any:
        if not isinstance(source, str):
            return source
        prefix, sep, rest = source.partition(":")
        if sep and prefix in ("primitive", "pyvista"):
            return source
        if sep and prefix == "list":
            return f"list:{(base / rest).resolve()}"
        return str((base / source).resolve())

    pile = data.get("generator", {}).get("pile") if isinstance(data.get("generator"), dict) else None
    if isinstance(pile, dict) and isinstance(pile.get("assets"), list):
        pile["assets"] = [fix(s) for s in pile["assets"]]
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
        raise SpecError(format_validation_error(e, source)) from None


def load_spec(path: str | Path, overrides: list[str] = (), check_files: bool = True) -> Spec:
    """Read, override, validate and (by default) check every referenced file of a spec."""
    path = Path(path)
    data = read_toml(path)
    for item in overrides:
        apply_override(data, *parse_override(item))
    _absolutise(data, path.resolve().parent)
    spec = validate_data(data, str(path))
    if check_files:
        check_spec_files(spec, str(path))
    return spec


def check_spec_files(spec: Spec, source: str) -> None:
    """Load every asset the spec names, so a missing or broken file fails before any rendering."""
    from .assets import AssetError, load_source

    checks = [(f"generator.pile.assets[{i}]", s) for i, s in enumerate(spec.generator.pile.assets)]
    checks += [(f"objects[{i}].mesh", o.mesh) for i, o in enumerate(spec.objects)]
    for key, src in checks:
        try:
            load_source(src, Path("/"))
        except AssetError as e:
            raise SpecError(f"{source}: {key}: {e}") from None
    for i, o in enumerate(spec.objects):
        tex = o.material.texture
        if tex is not None and not Path(tex).is_file():
            raise SpecError(f"{source}: objects[{i}].material.texture: no such file: {tex}")


def json_schema() -> dict:
    schema = Spec.model_json_schema()
    schema["title"] = "WorldGen scene spec"
    return schema
