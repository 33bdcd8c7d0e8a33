"""Learning theta and sigma_n from votes: the evidence grid recovers them from synthetic votes, at a bounded cost."""

import numpy as np
import pytest

from exo_pbbo import PbBO
from exo_pbbo import preference_gp as pgp
from exo_pbbo.hyperparameters import EvidenceGrid
from exo_pbbo.kernels import RBF, KernelSpace
from exo_pbbo.likelihood import ProbitPreferenceLikelihood
from exo_pbbo.preference_gp import PreferenceGP
from exo_pbbo.wearers import SimulatedWearer
from exo_protocol.safe_bounds import SafeBounds

UNIT = np.array([[0.0, 1.0]] * 2)
SPACE = KernelSpace.for_bounds(UNIT, "unit")
# A wide grid and a weak prior centred away from the truth: the votes must do the work.
GRID = EvidenceGrid(4.0, 0.3, (0.125, 0.25, 0.5, 1, 2, 4, 8), (1 / 3, 1, 3), prior_sd=10.0)


def synthetic_votes(theta, sigma, seed, n_pts=40, n_votes=150):
    """Votes on a latent f drawn from a GP with ``theta``, answered with probit noise ``sigma``."""
    rng = np.random.default_rng(seed)
    x = rng.random((n_pts, 2))
    k = RBF(theta, SPACE)(x, x) + 1e-8 * np.eye(n_pts)
    f = np.linalg.cholesky(k) @ rng.standard_normal(n_pts)
    gp = PreferenceGP(RBF(4.0, SPACE), ProbitPreferenceLikelihood(0.3))
    for _ in range(n_votes):
        i, j = rng.choice(n_pts, 2, replace=False)
        gp.add_vote(x[i], x[j], 1 if f[i] - f[j] + np.sqrt(2) * sigma * rng.standard_normal() > 0 else -1)
    return gp


@pytest.mark.slow
@pytest.mark.parametrize("theta", [1.0, 16.0])
def test_evidence_recovers_the_length_scale(theta):
    chosen = [GRID.select(synthetic_votes(theta, 0.1, seed)).theta for seed in range(4)]
    assert abs(np.mean(np.log2(chosen)) - np.log2(theta)) <= 1.0  # within a factor of 2 on (geometric) average


@pytest.mark.slow
def test_evidence_recovers_the_noise():
    low = [GRID.select(synthetic_votes(1.0, 0.1, seed)).sigma_n for seed in range(4)]
    high = [GRID.select(synthetic_votes(1.0, 1.0, seed)).sigma_n for seed in range(4)]
    assert np.median(low) == pytest.approx(0.1)
    assert np.median(high) == pytest.approx(0.9)


def test_prior_keeps_the_configured_values_with_few_votes():
    gp = synthetic_votes(16.0, 0.1, 0, n_votes=3)
    sel = EvidenceGrid(4.0, 0.3, (0.25, 1, 4), (1 / 3, 1, 3), prior_sd=0.3).select(gp)
    assert (sel.theta, sel.sigma_n) == (4.0, 0.3)


def test_one_fit_per_grid_point(monkeypatch):
    fits = []
    real = pgp.PreferenceGP.fit

    def counting(self, start=None):
        if not self._fitted:
            fits.append(1)
        return real(self, start)

    monkeypatch.setattr(pgp.PreferenceGP, "fit", counting)
    gp = synthetic_votes(4.0, 0.1, 0)
    fits.clear()
    GRID.select(gp)
    assert len(fits) == GRID.size == 21


def test_pbbo_learns_its_hyperparameters_and_replays_them():
    b = SafeBounds().array()
    w = SimulatedWearer.random(4)
    opt = PbBO(b, seed=1)
    assert opt.hyperparameters == {"theta": 8.0, "sigma_n": 0.1}  # before any vote: the configured values
    for _ in range(12):
        x0, x1 = opt.propose()
        opt.observe(x0, x1, w.vote(x0, x1))
    learned = opt.hyperparameters
    assert learned["theta"] in [8.0 * f for f in opt.settings["theta_factors"]]
    assert learned["sigma_n"] in [pytest.approx(0.1 * f) for f in opt.settings["sigma_factors"]]
    replay = PbBO(b, seed=1)
    for x0, x1, p in opt.history:
        replay.observe(x0, x1, p)
    assert replay.hyperparameters == learned
    np.testing.assert_array_equal(replay.propose()[0], opt.propose()[0])
    fixed = PbBO(b, seed=1, hyperparameters="fixed")
    for x0, x1, p in opt.history:
        fixed.observe(x0, x1, p)
    assert fixed.hyperparameters == {"theta": 8.0, "sigma_n": 0.1}


def test_log_evidence_prefers_the_generating_noise():
    gp = synthetic_votes(4.0, 0.1, 3)
    ev = {s: gp.with_hyperparameters(gp.kernel.with_theta(4.0), gp.likelihood.with_sigma(s)).fit().log_evidence for s in (0.03, 0.1, 3.0)}
    assert ev[0.1] > ev[0.03] and ev[0.1] > ev[3.0]
    assert all(np.isfinite(v) for v in ev.values())


@pytest.mark.parametrize(
    ("kwargs", "why"),
    [
        ({"theta_factors": []}, r"PbBO\.theta_factors: expected at least one factor"),
        ({"sigma_factors": [1.0, -2.0]}, r"PbBO\.sigma_factors\[1\]: expected a value > 0"),
        ({"hyperparameters": "gradient"}, r"PbBO\.hyperparameters: expected one of 'fixed', 'evidence'"),
        ({"hyper_prior_sd": 0}, r"PbBO\.hyper_prior_sd: expected a value > 0"),
    ],
)
def test_bad_hyperparameter_settings_raise(kwargs, why):
    with pytest.raises(ValueError, match=why):
        PbBO(SafeBounds().array(), **kwargs)


def test_bad_grid_and_vote_scale_raise():
    with pytest.raises(ValueError, match="theta_factors must be a non-empty list"):
        EvidenceGrid(1.0, 0.1, (), (1.0,), 1.0)
    with pytest.raises(ValueError, match="must be > 0"):
        EvidenceGrid(0.0, 0.1, (1.0,), (1.0,), 1.0)
    gp = PreferenceGP(RBF(1.0, SPACE), ProbitPreferenceLikelihood(0.1))
    with pytest.raises(ValueError, match="noise scale must be a finite number > 0"):
        gp.add_vote(np.zeros(2), np.ones(2), 1, scale=0.0)
    assert gp.n_votes == 0
