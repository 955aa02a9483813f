"""The on-disk cache of processed assets and collision decompositions.

Entries are keyed by a content hash, so a cache never needs invalidating: changed input is a new
key. The folder is ``$WORLDGEN_CACHE`` (default ``~/.cache/worldgen``); an unwritable folder
just means no caching. Writes go through a temp file and a rename, so concurrent workers that
compute the same entry never see a half-written file.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

ENV_VAR = "WORLDGEN_CACHE"


def cache_dir(kind: str) -> Path | None:
    """``<cache>/<kind>``, created on demand; None if it cannot be created (caching is then off)."""
    root = os.environ.get(ENV_VAR) or str(Path.home() / ".cache" / "worldgen")
    path = Path(root) / kind
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return path if os.access(path, os.W_OK) else None


def content_key(*parts: bytes | str) -> str:
    h = hashlib.sha256()
    for p in parts:
        b = p.encode() if isinstance(p, str) else p
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


def write_atomic(path: Path, data: bytes) -> None:
    """Best effort: a failed write leaves no entry (the caller has its result anyway)."""
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except OSError:
        try:
            os.unlink(tmp)
        except (OSError, UnboundLocalError):
            pass
