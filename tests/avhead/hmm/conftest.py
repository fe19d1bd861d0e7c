"""Small known AV-HMMs to sample from."""

from __future__ import annotations

import numpy as np
import pytest

from avhead.hmm import AVHMM, HMMParams


def random_params(
    rng: np.random.Generator,
    *,
    n_states: int = 3,
    n_mixtures: int = 2,
    n_features: int = 4,
    separation: float = 3.0,
    covariance_type: str = "full",
    stay: float = 0.7,
) -> HMMParams:
    """A well-conditioned ergodic GMM-HMM with sticky states."""
    n, m, d = n_states, n_mixtures, n_features
    means = rng.normal(size=(n, m, d)) * separation
    a = rng.normal(size=(n, m, d, d)) * 0.5
    covars = a @ np.swapaxes(a, -1, -2) + 0.3 * np.eye(d)
    if covariance_type == "diag":
        covars = np.diagonal(covars, axis1=2, axis2=3).copy()
    trans = np.full((n, n), (1.0 - stay) / max(n - 1, 1)) + np.eye(n) * (
        stay - (1.0 - stay) / max(n - 1, 1)
    )
    if n == 1:
        trans = np.ones((1, 1))
    weights = rng.uniform(0.5, 1.5, size=(n, m))
    return HMMParams(
        startprob=np.full(n, 1.0 / n),
        transmat=trans,
        weights=weights / weights.sum(axis=1, keepdims=True),
        means=means,
        covars=covars,
        covariance_type=covariance_type,
    )


def sample_sequences(params: HMMParams, n_sequences: int, length: int, seed: int):
    model = AVHMM.from_params(params)
    X = np.concatenate([model.sample(length, random_state=seed + i)[0] for i in range(n_sequences)])
    return X, np.full(n_sequences, length)


@pytest.fixture
def small_params(rng) -> HMMParams:
    return random_params(rng)


@pytest.fixture
def make_params():
    """``make_params(rng, **kwargs) -> HMMParams`` (see :func:`random_params`)."""
    return random_params


@pytest.fixture
def sample():
    """``sample(params, n_sequences, length, seed) -> (X, lengths)``."""
    return sample_sequences
