"""Candidate sets for the acquisition: uniform in the safe box and the paper's adaptive
sampling distribution ``omega_t = N(mu_s, Sigma_s)`` fitted to softmax(mu)-weighted
observed points. Pure functions of their inputs and a numpy ``Generator``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def uniform(bounds: Array, n: int, rng: np.random.Generator) -> Array:
    """``n`` points uniform in the box ``bounds`` (d, 2)."""
    lo, hi = bounds[:, 0], bounds[:, 1]
    return lo + (hi - lo) * rng.random((n, len(bounds)))


def softmax_weights(mu: Array, temperature: float, normalize: bool) -> Array:
    """``softmax(mu / T)``; with ``normalize``, mu is first divided by its std.

    The paper's form (``T = 1``, no normalization) turns one-hot once the latent values
    spread by a few units (they do: sigma_n = 0.1 makes votes nearly deterministic), and
    the fitted Gaussian then collapses onto one point. Normalizing keeps the weights on
    a scale that does not depend on how confident the GP has become.
    """
    z = np.asarray(mu, dtype=float)
    if normalize and len(z) > 1:
        sd = z.std()
        z = (z - z.mean()) / (sd if sd > 1e-12 else 1.0)
    z = z / temperature
    z = z - z.max()
    w = np.exp(z)
    return w / w.sum()


def fit_sampling_gaussian(points: Array, weights: Array, bounds: Array, min_std_frac: float) -> tuple[Array, Array]:
    """Weighted maximum-likelihood mean and covariance of ``points`` (eq. in Sec. 3.3).

    ``min_std_frac`` adds a floor, as a fraction of each coordinate's safe range, to the
    standard deviation (0 reproduces the paper exactly).
    """
    mean = weights @ points
    dev = points - mean
    cov = (weights[:, None] * dev).T @ dev
    floor = (min_std_frac * (bounds[:, 1] - bounds[:, 0])) ** 2
    cov = 0.5 * (cov + cov.T) + np.diag(floor)
    return mean, cov


def gaussian(mean: Array, cov: Array, bounds: Array, n: int, rng: np.random.Generator, mode: str = "resample") -> Array:
    """``n`` draws from N(mean, cov) kept inside the box.

    ``mode="clip"`` is the paper's ``clip(x, bounds)``: every draw outside lands on a face
    or corner of the box, and with a broad Gaussian a large share of the candidates sit on
    the boundary, where the GP variance is largest and its mean extrapolates, so the UCB
    keeps proposing extreme corner profiles. ``mode="resample"`` (default) draws again for
    the points outside (a truncated Gaussian), clipping only what is still outside after
    a few rounds.
    """
    if mode not in ("resample", "clip"):
        raise ValueError(f"out-of-bounds mode must be 'resample' or 'clip', got {mode!r}")
    d = len(mean)
    w, v = np.linalg.eigh(cov)
    root = v * np.sqrt(np.clip(w, 0.0, None))
    lo, hi = bounds[:, 0], bounds[:, 1]
    pts = mean + rng.standard_normal((n, d)) @ root.T
    if mode == "resample":
        for _ in range(8):
            bad = np.any((pts < lo) | (pts > hi), axis=1)
            if not bad.any():
                break
            pts[bad] = mean + rng.standard_normal((int(bad.sum()), d)) @ root.T
    return np.clip(pts, lo, hi)
