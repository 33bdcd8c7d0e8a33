"""The one seed rule (shared/seeds.py)."""

import argparse

import numpy as np
import pytest

from exo_protocol.seeds import MAX_SEED, check_seed, seed_arg


def test_integers_from_zero_to_sqlites_largest_are_seeds():
    assert [check_seed(s) for s in (0, 7, np.int64(5), np.uint32(9), MAX_SEED)] == [0, 7, 5, 9, MAX_SEED]
    assert seed_arg("9223372036854775807") == MAX_SEED and seed_arg(" 12 ") == 12


@pytest.mark.parametrize("bad", [-1, MAX_SEED + 1, 1.0, "3", None, True, np.float64(2.0)])
def test_anything_else_is_refused(bad):
    with pytest.raises(ValueError, match="seed must be a non-negative integer of at most 2\\*\\*63 - 1"):
        check_seed(bad)


@pytest.mark.parametrize("text", ["-1", "9223372036854775808", "1.5", "x", ""])
def test_a_command_line_seed_is_refused_with_what_was_typed(text):
    with pytest.raises(argparse.ArgumentTypeError, match=f"got {text!r}"):
        seed_arg(text)
