"""What every training consumer (tinydepth, ajna) does the same way: deterministic training, scoped to the run.

Reproducible training needs process-wide switches: torch's deterministic-algorithms flag, cuBLAS's
workspace variable on CUDA, the global RNG that seeds the weights, and (optionally) the intra-op
thread count. A ``train()`` called from a notebook, a test or another consumer must not leave them
changed, so :func:`deterministic` sets them for the length of a ``with`` block and restores the
caller's values after it, also when the block raises. Consumers import this and nothing of each other.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

import torch

CUBLAS_WORKSPACE = "CUBLAS_WORKSPACE_CONFIG"


@contextmanager
def deterministic(device: torch.device | str = "cpu", threads: int | None = None) -> Iterator[None]:
    """Deterministic kernels, a private global RNG and (``threads``) a thread count inside the block only."""
    device = torch.device(device)
    enabled = torch.are_deterministic_algorithms_enabled()
    warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    cublas = os.environ.get(CUBLAS_WORKSPACE)
    num_threads = torch.get_num_threads()
    with torch.random.fork_rng(devices=[device.index or 0] if device.type == "cuda" else []):
        try:
            torch.use_deterministic_algorithms(True, warn_only=True)
            if device.type == "cuda":
                os.environ.setdefault(CUBLAS_WORKSPACE, ":4096:8")
            if threads is not None:
                torch.set_num_threads(threads)
            yield
        finally:
            torch.use_deterministic_algorithms(enabled, warn_only=warn_only)
            torch.set_num_threads(num_threads)
            if cublas is None:
                os.environ.pop(CUBLAS_WORKSPACE, None)
            else:
                os.environ[CUBLAS_WORKSPACE] = cublas
