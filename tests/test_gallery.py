"""docs/gallery.md shows every shipped spec: a spec added without its picture fails here."""

from __future__ import annotations

import importlib.util

from conftest import ROOT, SPECS


def _gallery():
    spec = importlib.util.spec_from_file_location("make_gallery", ROOT / "docs" / "make_gallery.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_gallery_has_a_picture_of_every_shipped_spec():
    gallery = _gallery()
    shown = {spec for spec, _, _ in gallery.PICTURES.values()}
    assert {p.name for p in SPECS.glob("*.toml")} <= shown
    page = (ROOT / "docs" / "gallery.md").read_text()
    for name in gallery.PICTURES:
        assert (ROOT / "docs" / gallery.IMAGES / f"{name}.png").is_file(), name
        assert f"({gallery.IMAGES}/{name}.png)" in page, name
