"""Clip-onset timing per mode (lab / online) in the responses report."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.timing import clip_onset_summary, plot_clip_onsets


def test_summary_per_mode_with_known_values():
    lab = np.arange(1.0, 101.0)  # 1 .. 100 ms
    online = np.array([20.0, 30.0, 40.0, np.nan])  # one trial not measured
    trials = pd.DataFrame(
        {
            "participant": ["L"] * 100 + ["W1", "W1", "W2", "W2"],
            "mode": ["lab"] * 100 + ["online"] * 4,
            "clip_onset_ms": np.concatenate([lab, online]),
        }
    )
    summary = clip_onset_summary(trials).set_index("mode")
    assert list(summary.index) == ["lab", "online"]
    assert summary.loc["lab", "n_trials"] == 100 and summary.loc["lab", "median"] == 50.5
    assert summary.loc["lab", "p90"] == pytest.approx(np.percentile(lab, 90))
    assert summary.loc["online", "n_trials"] == 3 and summary.loc["online", "n_participants"] == 2
    assert summary.loc["online", "max"] == 40.0 and summary.loc["online", "min"] == 20.0
    fig = plot_clip_onsets(trials)
    assert len(fig.axes[0].patches) > 0


def test_no_measured_onsets_no_section():
    assert clip_onset_summary(pd.DataFrame({"participant": ["a"], "response": ["ba"]})).empty
    frame = pd.DataFrame({"participant": ["a"], "clip_onset_ms": [np.nan]})
    assert clip_onset_summary(frame).empty  # simulated sessions: no timing
    # a CSV without a mode column counts as lab data
    frame = pd.DataFrame({"participant": ["a", "b"], "clip_onset_ms": [5.0, 7.0]})
    assert clip_onset_summary(frame)["mode"].tolist() == ["lab"]


def test_report_shows_online_beside_lab(tmp_path):
    from analysis.report import analyse_responses, write_response_report
    from analysis.responses import load_responses
    from perceptual.store import ResponseStore
    from perceptual.trials import ClipSpec, plan_trials

    labels = ["ba", "da", "ga", "ka"]
    clips = [
        ClipSpec(f"m{n}", f"clips/m{n}.mp4", "main", cond, snr, lab, f"t{lab}")
        for n, (lab, cond, snr) in enumerate(
            (lab, cond, snr)
            for lab in labels
            for cond in ("audio_only", "natural")
            for snr in (-5.0, -10.0)
        )
    ]
    rng = np.random.default_rng(0)
    path = tmp_path / "responses.sqlite"
    with ResponseStore(path) as store:
        for k, (code, mode, onset) in enumerate(
            [("LAB1", "lab", 10.0), ("LAB2", "lab", 12.0), ("WEB1", "online", 30.0)]
        ):
            record = store.create_session(
                participant=code, trials=plan_trials(clips=clips, seed=k), protocol_name="t",
                protocol_sha256="a" * 64, stimuli_sha256="b" * 64, stimuli_path="/s", seed=k,
                randomisation="full", response_labels=labels, mode=mode,
            )  # fmt: skip
            for t in store.planned_trials(record.session):
                store.record_response(
                    record.session, t.index, response=str(rng.choice(labels)), rt_ms=700.0,
                    input="mouse", trial_onset_utc="2026-01-01T00:00:00+00:00",
                    clip_onset_ms=onset + t.index,
                )  # fmt: skip
    responses = load_responses(path)
    assert set(responses.trials["mode"]) == {"lab", "online"}
    out = write_response_report(analyse_responses(responses, n_resamples=200), tmp_path / "rep")
    timing = pd.read_csv(out / "timing.csv").set_index("mode")
    assert timing.loc["lab", "n_trials"] == 32 and timing.loc["online", "n_trials"] == 16
    assert timing.loc["online", "min"] == 30.0 and timing.loc["lab", "min"] == 10.0
    html = (out / "report.html").read_text("utf-8")
    assert "Presentation timing" in html and (out / "timing.png").is_file()
