"""trainkit.deterministic: on inside the block, the caller's settings back after it (also after an error)."""

from __future__ import annotations

import pytest
import torch

from trainkit import deterministic


def test_switches_hold_inside_the_block_and_are_restored_after_it():
    threads = torch.get_num_threads()
    torch.manual_seed(123)
    rng = torch.get_rng_state()
    assert not torch.are_deterministic_algorithms_enabled()
    with deterministic("cpu", threads=1):
        assert torch.are_deterministic_algorithms_enabled() and torch.is_deterministic_algorithms_warn_only_enabled()
        assert torch.get_num_threads() == 1
        torch.manual_seed(7)
        torch.rand(3)
    assert not torch.are_deterministic_algorithms_enabled()
    assert torch.get_num_threads() == threads
    assert torch.equal(torch.get_rng_state(), rng)


def test_an_error_inside_restores_them_too():
    with pytest.raises(RuntimeError, match="inside"):
        with deterministic(torch.device("cpu"), threads=1):
            raise RuntimeError("inside")
    assert not torch.are_deterministic_algorithms_enabled()


def test_a_caller_that_had_determinism_on_keeps_it():
    torch.use_deterministic_algorithms(True)
    try:
        with deterministic("cpu"):
            assert torch.is_deterministic_algorithms_warn_only_enabled()
        assert torch.are_deterministic_algorithms_enabled()
        assert not torch.is_deterministic_algorithms_warn_only_enabled()
    finally:
        torch.use_deterministic_algorithms(False)
