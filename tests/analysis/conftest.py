"""Fixtures for the analysis tests: simulated perceptual-test responses with a known truth
(the synthetic corpus and model are in tests/conftest.py)."""

from __future__ import annotations

import pandas as pd
import pytest

from analysis.responses import Responses, responses_from_frame
from analysis.simulate import simulate_responses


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
