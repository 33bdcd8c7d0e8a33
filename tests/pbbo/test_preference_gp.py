import numpy as np
import pytest

from exo_pbbo.kernels import RBF, AnchoredRBF, KernelSpace
from exo_pbbo.likelihood import ProbitPreferenceLikelihood
from exo_pbbo.preference_gp import PreferenceGP

BOUNDS = np.array([[0.0, 1.0]] * 3)


def make_gp(kernel="rbf", sigma=0.1, theta=5.0):
    space = KernelSpace.for_bounds(BOUNDS, "unit")
    k = RBF(theta, space) if kernel == "rbf" else AnchoredRBF(theta, space, np.full(3, 0.5))
    return PreferenceGP(k, ProbitPreferenceLikelihood(sigma))


def random_votes(gp, n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        a, b = rng.random(3), rng.random(3)
        gp.add_vote(a, b, 1 if a.sum() > b.sum() else -1)
    return gp


@pytest.mark.parametrize("sigma", [0.1, 0.5])
def test_gradient_and_hessian_match_finite_differences(sigma):
    gp = random_votes(make_gp(sigma=sigma), 8)
    f = np.random.default_rng(1).standard_normal(len(gp.points)) * 0.3
    _, g, H = gp.objective_f(f)
    eps = 1e-5
    fd_g = np.zeros_like(f)
    fd_H = np.zeros((len(f), len(f)))
    for i in range(len(f)):
        e = np.zeros_like(f)
        e[i] = eps
        fd_g[i] = (gp.objective_f(f + e)[0] - gp.objective_f(f - e)[0]) / (2 * eps)
        fd_H[:, i] = (gp.objective_f(f + e)[1] - gp.objective_f(f - e)[1]) / (2 * eps)
    np.testing.assert_allclose(g, fd_g, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(H, fd_H, rtol=1e-4, atol=1e-4)


def test_map_is_stationary_and_mean_reproduces_mu():
    gp = random_votes(make_gp(), 10).fit()
    _, g, _ = gp.objective_f(gp.mu)
    assert np.abs(g).max() < 1e-6
    mean, var = gp.predict(gp.points)
    np.testing.assert_allclose(mean, gp.mu, atol=1e-9)
    assert np.all(var >= 0) and np.all(var <= 1)


def test_posterior_orders_points_as_votes_say():
    gp = make_gp()
    p = [np.array([0.1, 0.1, 0.1]), np.array([0.5, 0.5, 0.5]), np.array([0.9, 0.9, 0.9])]
    for _ in range(3):
        gp.add_vote(p[2], p[1], 1)
        gp.add_vote(p[1], p[0], 1)
    mean, _ = gp.predict(np.array(p))
    assert mean[2] > mean[1] > mean[0]


@pytest.mark.parametrize("kernel", ["rbf", "anchored"])
def test_robust_to_identical_contradictory_duplicate_and_far_points(kernel):
    gp = make_gp(kernel)
    a, b = np.array([0.2, 0.3, 0.4]), np.array([0.8, 0.7, 0.6])
    for _ in range(50):
        gp.add_vote(a, b, 1)
    gp.fit()
    assert np.all(np.isfinite(gp.mu))
    for _ in range(50):
        gp.add_vote(a, b, -1)  # now fully contradicted
    gp.add_vote(np.full(3, 0.5), b, 1)  # the anchored kernel's zero-variance anchor
    mean, var = gp.predict(np.array([a, b, [1e6, -1e6, 3.0], [0.5, 0.5, 0.5]]))
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(var))
    assert len(gp.points) == 3  # duplicates share one column
    assert var[2] == pytest.approx(1.0 if kernel == "rbf" else 1.0, abs=1e-6)


def test_anchored_kernel_pins_the_anchor():
    gp = random_votes(make_gp("anchored"), 6)
    mean, var = gp.predict(np.full((1, 3), 0.5))
    assert mean[0] == pytest.approx(0.0, abs=1e-12) and var[0] == pytest.approx(0.0, abs=1e-12)


def test_extreme_z_is_finite():
    lik = ProbitPreferenceLikelihood(0.1)
    z = np.array([-1e4, -40.0, 0.0, 40.0, 1e4])
    assert np.all(np.isfinite(lik.dlog_dz(z)))
    assert np.all(np.isfinite(lik.neg_d2log_dz2(z)))
    assert np.isfinite(lik.log_lik(z))
