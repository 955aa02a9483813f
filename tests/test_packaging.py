"""The explicit package list in pyproject.toml covers every package folder (a regular install needs it)."""

from __future__ import annotations

import tomllib

from conftest import ROOT


def test_every_package_folder_is_listed():
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(tool["packages"])
    found = set()
    for name, folder in tool["package-dir"].items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            found.add(".".join([name, *rel.parts]))
    # package-dir maps whole trees; sub-packages found under a mapped folder must be listed too
    assert found - listed == set(), f"add to [tool.setuptools] packages: {sorted(found - listed)}"
