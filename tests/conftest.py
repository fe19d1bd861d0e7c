"""Shared fixtures: a seeded rng, the reference-data folder, headless Qt and EGL."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

# Headless by default: Qt offscreen, pyrender on EGL. Set before any test imports them.
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("MPLBACKEND", "Agg")

SEED = 20110711  # ICME 2011


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh, seeded random generator for each test."""
    return np.random.default_rng(SEED)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The reference data folder (AVHEAD_DATA); skips the test when it is absent."""
    env = os.environ.get("AVHEAD_DATA")
    if not env:
        pytest.skip(
            "reference data not available: set AVHEAD_DATA to a folder laid out like "
            "shared/data (CI sets AVHEAD_DATA=../shared/data)"
        )
    path = Path(env).expanduser().resolve()
    if not (path / "candide3" / "candide3.wfm").is_file():
        pytest.skip(
            f"AVHEAD_DATA={env} does not hold the reference data (no candide3/candide3.wfm)"
        )
    return path


# A small synthetic corpus and a model trained on it (session-wide: training takes seconds).


@pytest.fixture(scope="session")
def synthetic_corpus(tmp_path_factory):
    from avhead.synthetic import make_synthetic_corpus

    root = tmp_path_factory.mktemp("synthetic") / "corpus"
    return make_synthetic_corpus(root, n_utterances=16, duration_s=(2.0, 3.0), random_state=5)


@pytest.fixture(scope="session")
def synthetic_model(synthetic_corpus):
    from avhead.features import FeatureConfig
    from avhead.training import TrainingSettings, train_model

    return train_model(
        synthetic_corpus,
        config=FeatureConfig(context=1),
        settings=TrainingSettings(n_states=4, n_mixtures=2, n_iter=15, random_state=0),
    )


@pytest.fixture(scope="session")
def synthetic_model_file(synthetic_model, tmp_path_factory):
    return synthetic_model.save(tmp_path_factory.mktemp("model") / "talker.avhmm")


@pytest.hookimpl(wrapper=True, trylast=True)  # inside pytest-qt's own widget closing
def pytest_runtest_teardown(item, nextitem):
    """Close and delete every top-level Qt widget a test left behind, before the test's own
    fixtures (a response store, a server) are torn down: a window of an earlier test, with its
    timers and media players, must not act inside a later test in the same worker."""
    import sys

    widgets = sys.modules.get("PySide6.QtWidgets")
    app = widgets.QApplication.instance() if widgets is not None else None
    if app is not None:
        from PySide6.QtCore import QCoreApplication, QEvent

        for widget in widgets.QApplication.topLevelWidgets():
            force_close = getattr(widget, "force_close", None)
            if callable(force_close) and widget.isVisible():
                force_close()
            widget.close()
            widget.deleteLater()
        QCoreApplication.sendPostedEvents(None, QEvent.Type.DeferredDelete)
    return (yield)
