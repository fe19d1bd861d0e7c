"""A small synthetic corpus and a model trained on it, shared by the tests of this folder."""

from __future__ import annotations

import pytest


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
