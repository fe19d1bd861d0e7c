"""The response store as the GUI writes it (perceptual.store), read by analysis.

Skipped until perceptual.store is on this branch; it then checks that analysis reads what the
GUI's real writer produces — the store itself and its CSV export — without importing the GUI.
"""

from __future__ import annotations

import pytest

pytest.importorskip("perceptual.store")
pytest.importorskip("perceptual.observer")

from analysis.report import analyse_responses, write_response_report
from analysis.responses import load_responses

ROWS, COLUMNS = ("b", "d", "sh"), ("a", "i")
LABELS = [r + c for r in ROWS for c in COLUMNS]
CONDITIONS = ("audio_only", "natural", "synthetic_audio", "synthetic_true")


def _clips():
    from perceptual.trials import ClipSpec

    specs = [
        ClipSpec(f"m{n:03d}", f"clips/m{n:03d}.mp4", "main", cond, snr, lab, f"tok{lab}")
        for n, (lab, cond, snr) in enumerate(
            (lab, cond, snr) for lab in LABELS for cond in CONDITIONS for snr in (-10.0, -20.0)
        )
    ]
    specs += [
        ClipSpec(f"p{n}", f"clips/p{n}.mp4", "practice", "natural", -5.0, LABELS[n], "tokp")
        for n in range(2)
    ]
    return specs


def test_real_store_and_its_export(tmp_path):
    from perceptual.observer import LabelSpace, make_panel, run_simulated_session
    from perceptual.session import start_session
    from perceptual.store import ResponseStore
    from perceptual.trials import plan_trials

    space = LabelSpace(
        LABELS, rows=ROWS, columns=COLUMNS, grid=[[r + c for c in COLUMNS] for r in ROWS]
    )
    path = tmp_path / "responses.sqlite"
    with ResponseStore(path) as store:
        for k, observer in enumerate(make_panel(5, seed=3)):
            session = start_session(
                store,
                participant=observer.participant,
                trials=plan_trials(clips=_clips(), seed=k, practice_trials=2),
                protocol_name="tiny",
                protocol_sha256="a" * 64,
                stimuli_sha256="b" * 64,
                stimuli_path="/stimuli",
                seed=k,
                randomisation="full",
                response_labels=LABELS,
                kind="simulated",
            )
            # the last participant stops after 20 trials (an interrupted session)
            run_simulated_session(session, observer, space, **({"limit": 20} if k == 4 else {}))
        export = store.export_csv(tmp_path / "export.csv")
    responses = load_responses(path)
    assert responses.labels.labels == tuple(LABELS) and responses.labels.name == "tiny"
    assert len(responses.participants) == 5
    assert responses.n_practice == 5 * 2
    assert len(responses.trials) == 4 * 48 + 18
    assert responses.conditions == CONDITIONS and responses.snrs_db == (-10.0, -20.0)
    exported = load_responses(export, labels=responses.labels)
    assert len(exported.trials) == len(responses.trials)
    assert exported.trials["correct"].sum() == responses.trials["correct"].sum()
    analysis = analyse_responses(responses, n_resamples=200)
    out = write_response_report(analysis, tmp_path / "report")
    assert (out / "table1.md").is_file()
