"""PbBO takes its typed settings; by key, they read and change as the typed ones do."""

import dataclasses

import numpy as np
import pytest

from exo_pbbo import PbBO
from exo_pbbo.settings import OptimizerSettings, load_pbbo_config
from exo_pbbo.wearers import SimulatedWearer
from exo_protocol.safe_bounds import SafeBounds

B = SafeBounds().array()


def trace(opt: PbBO, seed: int, votes: int = 8) -> list[np.ndarray]:
    wearer = SimulatedWearer.random(seed)
    out = []
    for _ in range(votes):
        a, b = opt.propose()
        opt.observe(a, b, wearer.vote(a, b))
        out += [a, b]
    return [*out, opt.best()]


@pytest.mark.parametrize("seed", [0, 3])
def test_typed_settings_keywords_and_the_config_file_give_the_same_session_bit_for_bit(seed):
    cfg = load_pbbo_config()
    typed = dataclasses.replace(cfg.optimizer, n_candidates=300, beta0=4.0)
    runs = [
        PbBO(B, seed=seed, settings=typed),
        PbBO(B, seed=seed, n_candidates=300, beta0=4.0),
        PbBO(B, seed=seed, settings=cfg.optimizer, n_candidates=300, beta0=4.0),
    ]
    first = trace(runs[0], seed)
    for opt in runs[1:]:
        assert opt.config == typed
        for x, y in zip(first, trace(opt, seed), strict=True):
            np.testing.assert_array_equal(x, y)
    from_file = PbBO.from_config(cfg, seed=seed, n_candidates=300)
    by_hand = PbBO(cfg.safe_bounds.array(), seed=seed, x_init=cfg.initial_profile, settings=cfg.optimizer, n_candidates=300)
    for x, y in zip(trace(from_file, seed), trace(by_hand, seed), strict=True):
        np.testing.assert_array_equal(x, y)


def test_typed_settings_are_checked_by_the_same_rules_as_keywords():
    with pytest.raises(ValueError, match=r"PbBO\.theta: expected a value > 0"):
        PbBO(B, settings=OptimizerSettings(theta=-1.0))


def test_settings_by_key_change_the_typed_settings_and_refuse_what_the_model_was_built_from():
    opt = PbBO(B, seed=1, n_candidates=200)
    assert dict(opt.settings) == dataclasses.asdict(opt.config) and len(opt.settings) == len(dataclasses.fields(OptimizerSettings))
    opt.settings["recommend"] = "mean"
    assert opt.config.recommend == "mean"
    opt.settings.update({"recommend_kappa": 2.0, "n_candidates": np.int64(150)})
    assert (opt.config.recommend_kappa, opt.config.n_candidates) == (2.0, 150)
    kept = dict(opt.settings)
    opt.settings["recommend"] = "last"
    opt.settings = kept  # every key, the built-from ones unchanged
    assert opt.config.recommend == "mean"
    opt.settings["theta_factors"].append(99.0)  # a copy
    assert 99.0 not in opt.config.theta_factors
    with pytest.raises(ValueError, match=r"PbBO\.recommend: expected one of"):
        opt.settings["recommend"] = "best"
    with pytest.raises(ValueError, match=r"PbBO\.theta: fixed once the model is built"):
        opt.settings["theta"] = 2.0
    with pytest.raises(ValueError, match=r"PbBO\.nope: unknown key"):
        opt.settings["nope"] = 1
    with pytest.raises(KeyError):
        opt.settings["nope"]
    with pytest.raises(TypeError):
        del opt.settings["recommend"]
    assert opt.config.recommend == "mean" and opt.config.theta == 8.0
