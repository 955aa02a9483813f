"""Spec parsing and validation: each bad spec gives its one-line message naming the key."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import SPECS

from worldgen.randomness import Choice, IntRange, Uniform, draw, scene_rng
from worldgen.spec import SpecError, json_schema, load_spec
from worldgen.validate import load_checked_spec

BAD = [
    (["dataset.scenes=0"], "dataset.scenes: Input should be greater than or equal to 1 (got 0)"),
    (["dataset.bogus=1"], "dataset.bogus: unknown key"),
    (["camera.resolution=[64]"], "camera.resolution: List should have at least 2 items"),
    (["camera.resolution=[64, 0]"], "camera: resolution must be [W, H] with 1 <= W, H <= 16384"),
    (["camera.resolution='big'"], "camera.resolution: Input should be a valid list"),
    (["generator.kind='town'"], "generator.kind: Input should be 'pile'"),
    (["generator.pile.count={uniform=[1, 2]}"], "generator.pile.count: expected an integer, { int = [a, b] }"),
    (["generator.pile.size={uniform=[-1, 2]}"], "generator.pile.size: must be > 0.0, got -1.0"),
    (["generator.pile.size={uniform=[2, 1]}"], "generator.pile.size: { uniform = [a, b] } needs a <= b"),
    (["generator.pile.size={normal=[0.2, -1]}"], "generator.pile.size: { normal = [mu, sigma] } needs sigma >= 0"),
    (["generator.pile.size={poisson=3}"], "generator.pile.size: expected a number, { uniform = [a, b] }"),
    (["generator.pile.physics.restitution=1.5"], "generator.pile.physics.restitution: must be <= 1.0, got 1.5"),
    (["generator.pile.physics.timestep=0.007"], "timestep: 0.007 s does not divide 1/fps"),
    (["generator.pile.assets=['primitive:cub']"], "generator.pile.assets[0]: unknown primitive 'cub'"),
    (["generator.pile.assets=['missing/mesh.obj']"], "generator.pile.assets[0]: no such file"),
    (["generator.pile.assets=['list:nolist.txt']"], "generator.pile.assets[0]:"),
    (["objects[0].scale=-2"], "objects[0].scale: must be > 0.0, got -2.0"),
    (["objects[0].material.color=[1, 2, 0]"], "objects[0].material.color[1]: must be <= 1.0, got 2.0"),
    (["camera.fx=300"], "camera: give either fov or fx/fy/cx/cy, not both"),
    (["camera.fov=0"], "camera.fov: Input should be greater than 0"),
    (["camera.motion='hover'"], "camera: [camera.orbit] is given but camera.motion is 'hover'"),
    (["camera.motion='spiral'"], "camera.motion: Input should be 'static', 'orbit'"),
    (["outputs.depht=true"], "outputs.depht: unknown key"),
    (["render.renderer='povray'"], "render.renderer: Input should be 'raycast'"),
    (["camera.orbit.radius=nan"], "camera.orbit.radius: must be a finite number, got nan"),
    (["camera.orbit.target=[0, inf, 0]"], "camera.orbit.target[1]: must be a finite number, got inf"),
    (["camera.fov=true"], "camera.fov: expected a number, got a boolean (true)"),
    (["dataset.scenes=true"], "dataset.scenes: expected a number, got a boolean (true)"),
    (["dataset.scenes=2.0"], "dataset.scenes: Input should be a valid integer (got 2.0)"),
    (["dataset.seed=-1"], "dataset.seed: Input should be greater than or equal to 0"),
    (["generator.pile.count=true"], "generator.pile.count: expected a number, got a boolean (true)"),
    (["generator.pile.size={uniform=[0.1, inf]}"], "generator.pile.size: { uniform = ... } needs a list of two finite"),
    (["generator.pile.size={normal=[nan, 1]}"], "generator.pile.size: { normal = ... } needs a list of two finite"),
    (["light.azimuth={normal=[0, 1e307]}"], "light.azimuth: { normal = [mu, sigma] }: draws would overflow float64"),
    (["objects[0].material.color=[1, nan, 0]"], "objects[0].material.color[1]: must be a finite number, got nan"),
    (["outputs.depth=1"], "outputs.depth: Input should be a valid boolean (got 1)"),
]


@pytest.mark.parametrize("overrides,expected", BAD, ids=[b[0][0] for b in BAD])
def test_bad_spec_message(overrides, expected):
    with pytest.raises(SpecError) as e:
        load_checked_spec(SPECS / "pile.toml", overrides)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(str(SPECS / "pile.toml") + ": ")
    assert expected in msg, msg


def test_toml_syntax_error_names_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[dataset]\nname = "x"\nseed = = 3\n')
    with pytest.raises(SpecError, match=r"bad\.toml:3:\d+: invalid TOML"):
        load_spec(bad)


def test_missing_file_and_required_key(tmp_path):
    with pytest.raises(SpecError, match="no such spec file"):
        load_spec(tmp_path / "nope.toml")
    p = tmp_path / "s.toml"
    p.write_text('[dataset]\nname = "x"\nseed = 1\nscenes = 1\nframes = 1\n')
    with pytest.raises(SpecError, match="generator: required key is missing"):
        load_spec(p)


def test_asset_list_line_error(tmp_path):
    (tmp_path / "assets.txt").write_text("# models\n\nmodels/mug.obj\n")
    spec = tmp_path / "s.toml"
    spec.write_text((SPECS / "pile.toml").read_text())
    with pytest.raises(SpecError, match=r"assets\[0\]: .*assets\.txt:3: .*models/mug\.obj"):
        load_checked_spec(spec, ["generator.pile.assets=['list:assets.txt']"])


def test_overrides_apply_and_validate():
    spec = load_spec(
        SPECS / "pile.toml",
        ["dataset.scenes=2", "camera.resolution=[64,48]", "render.renderer=raycast", "objects[0].scale=0.5"],
    )
    assert spec.dataset.scenes == 2
    assert list(spec.camera.resolution) == [64, 48]
    assert spec.objects[0].scale == 0.5
    with pytest.raises(SpecError, match="--set dataset.scenes: value '\\[1' is not valid TOML"):
        load_spec(SPECS / "pile.toml", ["dataset.scenes=[1"])
    with pytest.raises(SpecError, match="index 3 is out of range"):
        load_spec(SPECS / "pile.toml", ["objects[3].scale=1"])


def test_randomisation_types_and_scene_streams():
    spec = load_spec(SPECS / "pile.toml")
    assert isinstance(spec.generator.pile.count, IntRange)
    assert isinstance(spec.generator.pile.size, Uniform)
    c = load_spec(SPECS / "pile.toml", ["generator.pile.count={choice=[3, 5]}"]).generator.pile.count
    assert isinstance(c, Choice)
    draws = {draw(c, scene_rng(1, i)) for i in range(50)}
    assert draws == {3, 5}
    # scene i's stream depends only on (seed, i): order and other scenes don't matter
    a = [scene_rng(7, i).random() for i in range(5)]
    b = [scene_rng(7, i).random() for i in reversed(range(5))][::-1]
    assert a == b and len(set(a)) == 5
    assert scene_rng(7, 0).random() != scene_rng(8, 0).random()


def test_normal_is_clipped_to_field_range():
    spec = load_spec(SPECS / "pile.toml", ["generator.pile.size={normal=[0.01, 1.0]}"])
    values = np.array([draw(spec.generator.pile.size, scene_rng(0, i)) for i in range(200)])
    assert (values > 0).all()


def test_sha_is_layout_independent(tmp_path):
    a = load_spec(SPECS / "pile.toml")
    bare = tmp_path / "pile.toml"  # same content, comments stripped
    bare.write_text(
        "\n".join(
            line.split(" #")[0] for line in (SPECS / "pile.toml").read_text().splitlines() if not line.startswith("#")
        )
    )
    assert a.sha256() == load_spec(bare).sha256()
    assert a.sha256() == load_spec(SPECS / "pile.toml", ["dataset.fps=24.0"]).sha256()
    assert a.sha256() != load_spec(SPECS / "pile.toml", ["dataset.seed=1"]).sha256()


def test_json_schema_covers_sections():
    schema = json_schema()
    json.dumps(schema)
    assert {"dataset", "generator", "objects", "camera", "light", "render", "outputs"} <= set(schema["properties"])
    assert schema["$defs"]["DatasetSpec"]["additionalProperties"] is False


def test_strict_rules_cover_any_new_table():
    """A table added anywhere (another generator, a sensor) gets the number rules without annotations."""
    from pydantic import ValidationError

    from worldgen.randomness import Num
    from worldgen.spec import Strict

    class Inner(Strict):
        pairs: list[tuple[float, float]] = []
        flag: bool = False

    class NewGenerator(Strict):
        rate: float = 1.0
        count: int | None = None
        spread: Num(ge=0.0) = 0.5
        inner: Inner = Inner()

    for bad in (
        {"rate": float("nan")},
        {"rate": float("-inf")},
        {"rate": True},
        {"count": True},
        {"count": 2**64},
        {"count": 3.0},
        {"spread": float("inf")},
        {"spread": {"uniform": [0, float("nan")]}},
        {"inner": {"pairs": [[0, 1], [2, float("inf")]]}},
        {"inner": {"flag": 1}},
    ):
        with pytest.raises(ValidationError):
            NewGenerator.model_validate(bad)
    ok = NewGenerator.model_validate({"rate": 2, "count": 5, "inner": {"pairs": [[0, 1]], "flag": True}})
    assert ok.rate == 2.0 and ok.count == 5 and ok.inner.pairs == [(0.0, 1.0)]


def test_bom_and_deep_nesting(tmp_path):
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + (SPECS / "pile.toml").read_bytes())
    assert load_spec(bom).sha256() == load_spec(SPECS / "pile.toml").sha256()
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(SpecError, match=r"deep\.toml: invalid TOML: arrays or tables nested too deeply"):
        load_spec(deep)
