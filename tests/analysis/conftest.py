"""Fixtures for the analysis tests: a small synthetic corpus and a model trained on it, and
simulated perceptual-test responses with a known truth."""

from __future__ import annotations

import pandas as pd
import pytest

from analysis.responses import Responses, responses_from_frame
from analysis.simulate import simulate_responses


@pytest.fixture(scope="session")
def synthetic_corpus(tmp_path_factory):
    from avhead.synthetic import make_synthetic_corpus

    root = tmp_path_factory.mktemp("synthetic") / "corpus"
    return make_synthetic_corpus(root, n_utterances=16, duration_s=(2.0, 3.0), random_state=5)


@pytest.fixture(scope="session")
def synthetic_model(synthetic_corpus):
    from avhead.features import FeatureConfig
    from avhead.training import train_model

    return train_model(
        synthetic_corpus,
        n_states=4,
        n_mixtures=2,
        config=FeatureConfig(context=1),
        n_iter=15,
        random_state=0,
    )


@pytest.fixture(scope="session")
def synthetic_model_file(synthetic_model, tmp_path_factory):
    return synthetic_model.save(tmp_path_factory.mktemp("model") / "talker.avhmm")


@pytest.fixture(scope="session")
def simulated() -> tuple[pd.DataFrame, object]:
    """The paper's design: 20 participants x 27 syllables x 4 conditions x 3 SNRs (6480 trials)."""
    return simulate_responses(n_participants=20, rng=7)


@pytest.fixture(scope="session")
def responses(simulated) -> Responses:
    frame, _truth = simulated
    return responses_from_frame(frame, source="simulated.csv")


@pytest.fixture
def responses_csv(tmp_path, simulated):
    path = tmp_path / "responses.csv"
    simulated[0].to_csv(path, index=False)
    return path
