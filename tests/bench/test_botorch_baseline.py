"""The BoTorch baseline (optional: runs only where the bench extra is installed)."""

import numpy as np
import pytest

pytest.importorskip("botorch")

from exo_bench.botorch_baseline import BoTorchEUBO  # noqa: E402
from exo_pbbo.wearers import wearer_set  # noqa: E402
from exo_protocol.safe_bounds import SafeBounds  # noqa: E402


def _session(seed: int, votes: int) -> list[np.ndarray]:
    bounds = SafeBounds().array()
    wearer = wearer_set("held-out", 1)[0]
    opt = BoTorchEUBO(bounds, seed=seed)
    out = []
    for _ in range(votes):
        a, b = opt.propose()
        opt.observe(a, b, wearer.vote(a, b))
        out += [a, b, opt.best()]
    return out


def test_a_botorch_session_is_a_function_of_its_seed_and_votes():
    import torch

    threads, numpy_draw = torch.get_num_threads(), np.random.get_state()[1][:4].copy()
    first, again, other = _session(0, 6), _session(0, 6), _session(1, 6)
    # the thread count and the global generators are the caller's again
    assert torch.get_num_threads() == threads and np.array_equal(np.random.get_state()[1][:4], numpy_draw)
    assert all(np.array_equal(x, y) for x, y in zip(first, again, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(first, other, strict=True))


def test_a_botorch_seed_follows_the_project_rule():
    for bad in (-1, 2**63, 1.5):
        with pytest.raises(ValueError, match="seed must be a non-negative integer"):
            BoTorchEUBO(SafeBounds().array(), seed=bad)
