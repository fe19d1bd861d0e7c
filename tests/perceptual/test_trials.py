"""perceptual.trials: seeded per-participant orders, SNR blocks, practice and breaks."""

from __future__ import annotations

import itertools
from collections import Counter
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from avhead.errors import ConfigError
from perceptual.errors import StimulusError
from perceptual.trials import ClipSpec, participant_seed, plan_trials
from tests.perceptual.experiment_helpers import clip_specs

CLIPS = clip_specs()
MAIN = [c for c in CLIPS if c.role == "main"]


def _ids(trials, role="main"):
    return [t.stimulus_id for t in trials if t.role == role]


def test_same_seed_same_order_and_other_participants_differ():
    a = plan_trials(clips=CLIPS, seed=participant_seed(7, "P01"), practice_trials=3)
    b = plan_trials(clips=CLIPS, seed=participant_seed(7, "P01"), practice_trials=3)
    c = plan_trials(clips=CLIPS, seed=participant_seed(7, "P02"), practice_trials=3)
    d = plan_trials(clips=CLIPS, seed=participant_seed(8, "P01"), practice_trials=3)
    assert a == b
    assert _ids(a) != _ids(c) and _ids(a) != _ids(d)
    assert participant_seed(7, "P01") == participant_seed(7, "P01") >= 0


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32), reps=st.integers(1, 3), blocked=st.booleans())
def test_every_main_clip_is_presented_repetitions_times(seed, reps, blocked):
    trials = plan_trials(
        clips=CLIPS, seed=seed, repetitions=reps,
        randomisation="blocked_by_snr" if blocked else "full",
    )  # fmt: skip
    counts = Counter(_ids(trials))
    assert set(counts) == {c.id for c in MAIN}
    assert set(counts.values()) == {reps}
    assert [t.index for t in trials] == list(range(len(trials)))
    assert [t.main_index for t in trials] == list(range(len(trials)))


def test_full_randomisation_mixes_snrs():
    trials = plan_trials(clips=CLIPS, seed=3)
    snrs = [t.snr_db for t in trials]
    changes = sum(a != b for a, b in itertools.pairwise(snrs))
    assert changes > len(snrs) // 4  # interleaved, not grouped
    assert {t.block for t in trials} == {1}


def test_blocked_by_snr_groups_and_breaks_between_blocks():
    orders = set()
    for participant in ("P01", "P02", "P03", "P04", "P05", "P06"):
        trials = plan_trials(
            clips=CLIPS, seed=participant_seed(1, participant), randomisation="blocked_by_snr"
        )
        blocks = {}
        for t in trials:
            blocks.setdefault(t.block, set()).add(t.snr_db)
        assert all(len(s) == 1 for s in blocks.values())
        assert sorted(next(iter(s)) for s in blocks.values()) == [-20.0, -10.0]
        breaks = [t.main_index for t in trials if t.break_before]
        assert breaks == [len(MAIN) // 2]  # exactly at the block boundary
        orders.add(trials[0].snr_db)
    assert orders == {-10.0, -20.0}  # block order varies between participants


def test_practice_first_cycled_when_short_and_breaks_every_n():
    trials = plan_trials(clips=CLIPS, seed=5, practice_trials=5, break_every=10)
    practice = trials[:5]
    assert all(t.role == "practice" and t.block == 0 and t.main_index is None for t in practice)
    assert sorted(Counter(t.stimulus_id for t in practice).values()) == [2, 3]
    assert all(t.role == "main" for t in trials[5:])
    assert [t.main_index for t in trials if t.break_before] == [10, 20, 30, 40]
    assert not any(t.break_before for t in practice)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"randomisation": "latin"}, ConfigError, "randomisation must be one of full"),
        ({"repetitions": 0}, ConfigError, "repetitions must be an integer >= 1"),
        ({"practice_trials": -1}, ConfigError, "practice_trials must be an integer >= 0"),
        ({"break_every": 2.5}, ConfigError, "break_every must be an integer >= 0"),
        ({"clips": [c for c in CLIPS if c.role == "practice"]}, StimulusError, "no main clips"),
        (
            {"clips": MAIN, "practice_trials": 2},
            StimulusError,
            "asks for 2 practice trials but the stimulus set has no practice clips",
        ),
        ({"clips": [replace(CLIPS[0], role="demo")]}, StimulusError, "role must be 'main' or"),
    ],
)
def test_bad_plans_are_refused(kwargs, error, message):
    args = {"clips": CLIPS, "seed": 0} | kwargs
    with pytest.raises(error, match=message):
        plan_trials(**args)


def test_clip_spec_from_manifest_entries():
    entry = {
        "id": "c1", "file": "clips/c1.mp4", "role": "main", "condition": "natural",
        "snr_db": -10, "label": "ba", "token": "t", "sha256": "x",
    }  # fmt: skip
    assert ClipSpec.from_clip(entry) == ClipSpec(
        "c1", "clips/c1.mp4", "main", "natural", -10.0, "ba", "t"
    )
