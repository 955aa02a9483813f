"""Byte identity: every shipped spec, rendered small, matches the checksums committed in tests/golden/.

The datasets are pure functions of the spec and of the dependencies' versions (constraints.txt: a
fresh install of newer releases changed the bytes of 16 of the 17 cases, with no code changed), so a refactor
that changes no behaviour changes no byte. Each case renders one shipped spec at a tiny override
(:data:`CASES`) in this process and compares the sha256 of every file of every shard (the manifest's
``files`` table) with ``tests/golden/shipped_specs.json``. Manifests and dataset.json are left out on
purpose: they embed the spec (and worldgen's version), which a new optional spec field changes without
changing any rendered byte.

A deliberate output change regenerates the golden file, in the same commit, with::

    python tests/test_byte_identity.py            # all cases; or name some: ... pile gap_cycles
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden" / "shipped_specs.json"
SMALL = ["dataset.scenes=2", "dataset.scenes_per_shard=1", "dataset.frames=3", "camera.resolution=[32,24]"]

# case name -> (spec file, extra overrides, slow?). Every spec in scenespecs/ has a raycast case;
# Cycles is covered by its own spec and by one task spec switched to it.
CASES: dict[str, tuple[str, list[str], bool]] = {
    **{p.stem: (p.name, [], False) for p in sorted((ROOT / "scenespecs").glob("*.toml"))},
    "pile_cycles": ("pile_cycles.toml", ["render.cycles.samples=2"], True),
    "gap_cycles": ("gap.toml", ['render.renderer="cycles"', "render.cycles.samples=2"], True),
}


def render_checksums(case: str) -> dict[str, dict[str, str]]:
    """``{shard id: {file name: sha256}}`` of the case's dataset, rendered in a temporary folder (sha256 of
    the files themselves, not the manifest's digests: the goldens predate the v3 manifests' blake3)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from conftest import render_in_process

    from worldgen.format import SHARDS_DIR, load_manifest, sha256_file
    from worldgen.spec import load_spec

    name, extra, _ = CASES[case]
    spec = load_spec(ROOT / "scenespecs" / name, SMALL + extra)
    with tempfile.TemporaryDirectory(prefix=f"worldgen-golden-{case}-") as tmp:
        out = render_in_process(spec, Path(tmp))
        return {
            folder.name: {f: sha256_file(folder / f) for f in sorted(load_manifest(folder)["files"])}
            for folder in sorted((out / SHARDS_DIR).iterdir())
        }


def _golden() -> dict:
    return json.loads(GOLDEN.read_text())


@pytest.mark.parametrize(
    "case", [pytest.param(c, marks=pytest.mark.slow) if slow else c for c, (_, _, slow) in CASES.items()]
)
def test_shipped_spec_bytes_match_golden(case):
    golden = _golden()
    assert case in golden, f"no golden checksums for {case}: run python tests/test_byte_identity.py {case}"
    got = render_checksums(case)
    assert got.keys() == golden[case].keys(), f"{case}: shards differ"
    for shard, files in golden[case].items():
        changed = sorted(f for f in files.keys() | got[shard].keys() if files.get(f) != got[shard].get(f))
        assert not changed, f"{case} {shard}: bytes changed in {changed[:5]}{' ...' if len(changed) > 5 else ''}"


def test_every_shipped_spec_has_a_case():
    assert {p.name for p in (ROOT / "scenespecs").glob("*.toml")} <= {name for name, _, _ in CASES.values()}
    assert set(_golden()) == set(CASES), "golden file and CASES disagree: regenerate"


if __name__ == "__main__":
    import os

    os.environ.setdefault("WORLDGEN_CACHE", tempfile.mkdtemp(prefix="worldgen-golden-cache-"))
    wanted = sys.argv[1:] or list(CASES)
    unknown = [c for c in wanted if c not in CASES]
    if unknown:
        sys.exit(f"unknown case(s) {unknown}; known: {', '.join(CASES)}")
    golden = _golden() if GOLDEN.exists() else {}
    golden = {c: v for c, v in golden.items() if c in CASES}
    for c in wanted:
        golden[c] = render_checksums(c)
        print(f"{c}: {sum(len(f) for f in golden[c].values())} files", flush=True)
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    GOLDEN.write_text(json.dumps(dict(sorted(golden.items())), indent=1, sort_keys=True) + "\n")
