"""BoTorch preferential-BO baseline (PairwiseGP + EUBO) behind the optimizer interface.

Optional: needs the ``bench`` extra (``pip install torch==2.13.0`` first, then
``pip install -e '.[bench]'``). Only the benchmark imports it.

Choices: parameters are scaled to the unit cube; the first pair is the initial profile
against a random point; "no preference" adds both orderings (as PbBO does); the
recommendation is the observed point of highest posterior mean.

Reproducible: a session's proposals depend only on its seed and its votes. Each fit and
each proposal seeds torch and numpy's global generator from ``(seed, votes so far)``
(PairwiseGP restarts a Laplace solve that does not converge from a start jittered by
numpy's global generator), and torch runs on one thread: the benchmark runs sessions in
parallel worker processes, and two-thread torch in each of two workers on two cores was
several times slower than one thread each.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from botorch.acquisition.preference import AnalyticExpectedUtilityOfBestOption
from botorch.fit import fit_gpytorch_mll
from botorch.models.pairwise_gp import PairwiseGP, PairwiseLaplaceMarginalLogLikelihood
from botorch.optim import optimize_acqf
from linear_operator.utils.warnings import NumericalWarning

from exo_pbbo.optimizer import check_bounds, check_point, check_pref
from exo_protocol.seeds import check_seed


@contextlib.contextmanager
def _one_torch_thread() -> Iterator[None]:
    """Torch on one thread, without linear_operator's notices of the jitter it adds to a
    nearly singular covariance (duplicate points make it expected, many times a session);
    torch's and numpy's global generators, which the session seeds, are restored after."""
    threads = torch.get_num_threads()
    numpy_state = np.random.get_state()
    torch.set_num_threads(1)
    try:
        with torch.random.fork_rng(devices=[]), warnings.catch_warnings():
            warnings.simplefilter("ignore", NumericalWarning)
            yield
    finally:
        torch.set_num_threads(threads)
        np.random.set_state(numpy_state)


class BoTorchEUBO:
    def __init__(self, bounds, seed: int = 0, x_init=None, num_restarts: int = 4, raw_samples: int = 128, **_: Any) -> None:
        self.bounds = check_bounds(bounds)
        self.seed = check_seed(seed)
        self.d = len(self.bounds)
        self.x_init = self.bounds.mean(axis=1) if x_init is None else check_point(x_init, self.bounds, "x_init")
        self.num_restarts, self.raw_samples = num_restarts, raw_samples
        self.points: list[np.ndarray] = []
        self.comparisons: list[tuple[int, int]] = []
        self.history: list[tuple[np.ndarray, np.ndarray, int]] = []
        self._model: PairwiseGP | None = None

    def _unit(self, x: np.ndarray) -> np.ndarray:
        return (x - self.bounds[:, 0]) / (self.bounds[:, 1] - self.bounds[:, 0])

    def _raw(self, u: np.ndarray) -> np.ndarray:
        return self.bounds[:, 0] + np.clip(u, 0, 1) * (self.bounds[:, 1] - self.bounds[:, 0])

    def _index(self, x: np.ndarray) -> int:
        for i, p in enumerate(self.points):
            if np.array_equal(p, x):
                return i
        self.points.append(x)
        return len(self.points) - 1

    def _seed(self) -> None:
        # a 32-bit hash of (seed, votes): any seed and any number of votes, collisions improbable
        n = int(np.random.SeedSequence([self.seed, len(self.history)]).generate_state(1)[0])
        torch.manual_seed(n)
        np.random.seed(n)

    def _fit(self) -> PairwiseGP:
        if self._model is None:
            self._seed()
            X = torch.tensor(np.array([self._unit(p) for p in self.points]), dtype=torch.float64)
            C = torch.tensor(self.comparisons, dtype=torch.long)
            model = PairwiseGP(X, C)
            fit_gpytorch_mll(PairwiseLaplaceMarginalLogLikelihood(model.likelihood, model))
            self._model = model
        return self._model

    def propose(self) -> tuple[np.ndarray, np.ndarray]:
        with _one_torch_thread():
            return self._propose()

    def _propose(self) -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng([self.seed, len(self.history)])
        if not self.comparisons:
            return self.x_init.copy(), self._raw(rng.random(self.d))
        model = self._fit()
        self._seed()
        acq = AnalyticExpectedUtilityOfBestOption(pref_model=model)
        unit = torch.stack([torch.zeros(self.d), torch.ones(self.d)]).to(torch.float64)
        cand, _ = optimize_acqf(acq, bounds=unit, q=2, num_restarts=self.num_restarts, raw_samples=self.raw_samples)
        a, b = (self._raw(c.detach().numpy()) for c in cand)
        if np.array_equal(a, b):
            b = self._raw(rng.random(self.d))
        return a, b

    def observe(self, x0, x1, pref: int) -> None:
        p = check_pref(pref)
        a, b = check_point(x0, self.bounds, "x0"), check_point(x1, self.bounds, "x1")
        i, j = self._index(a), self._index(b)
        if p >= 0:
            self.comparisons.append((i, j))
        if p <= 0:
            self.comparisons.append((j, i))
        self.history.append((a, b, p))
        self._model = None

    def best(self) -> np.ndarray:
        if not self.comparisons:
            return self.x_init.copy()
        with _one_torch_thread():
            model = self._fit()
            with torch.no_grad():
                X = torch.tensor(np.array([self._unit(p) for p in self.points]), dtype=torch.float64)
                posterior: Any = model.posterior(X)  # a GPyTorchPosterior, typed as the abstract Posterior (no .mean)
                mean = posterior.mean.squeeze(-1).numpy()
        return self.points[int(np.argmax(mean))].copy()
