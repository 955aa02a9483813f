"""The process's one cache of loaded assets (primitives, library variants, mesh files).

Entries are keyed by how an asset was made and dropped least recently used first. A file entry
remembers the files it was read from (mesh, .mtl) with their mtimes and is rebuilt when one of them
changes. Callers always get a copy, so no caller can change what the cache holds.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Iterable
from pathlib import Path

from .model import Asset

SIZE = 512


def _stamp(paths: Iterable[Path]) -> tuple:
    """((path, mtime_ns or None if missing), ...): an entry is valid while this is unchanged."""
    return tuple((p, p.stat().st_mtime_ns if p.is_file() else None) for p in paths)


class AssetCache:
    def __init__(self, size: int = SIZE):
        self.size = size
        self._entries: OrderedDict[tuple, tuple[tuple, Asset]] = OrderedDict()

    def get(self, key: tuple, make: Callable[[], tuple[Asset, list[Path]]]) -> Asset:
        """A copy of the asset under ``key``; ``make()`` gives (asset, files it was read from) on a miss."""
        hit = self._entries.get(key)
        if hit is None or _stamp(p for p, _ in hit[0]) != hit[0]:
            asset, deps = make()
            hit = self._entries[key] = (_stamp(deps), asset)
        self._entries.move_to_end(key)
        while len(self._entries) > self.size:
            self._entries.popitem(last=False)
        return hit[1].copy()

    def clear(self) -> None:
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)


CACHE = AssetCache()
