"""A clip whose end the media backend never reports does not stall a session."""

from __future__ import annotations

import pytest

pytest.importorskip("PySide6.QtMultimedia", reason="QtMultimedia (PySide6-Addons) is missing")

from tests.perceptual._media import write_recording


@pytest.mark.gui
def test_the_watchdog_ends_a_clip_whose_end_never_comes(qtbot, tmp_path, monkeypatch):
    from PySide6.QtMultimedia import QMediaPlayer

    from perceptual.gui import player as player_module

    monkeypatch.setattr(player_module, "WATCHDOG_MS", 500)
    view = player_module.VideoView()
    qtbot.addWidget(view)
    player = player_module.ClipPlayer(view)
    real = player._on_status

    def without_end(slot, status):  # the backend "forgets" to report the end of the media
        if status != QMediaPlayer.MediaStatus.EndOfMedia:
            real(slot, status)

    player._on_status = without_end
    clip = write_recording(tmp_path / "clip.mp4", n_frames=10)
    reports = []
    player.finished.connect(reports.append)
    player.play(clip)
    qtbot.waitUntil(lambda: bool(reports), timeout=20000)
    assert reports[0].path == str(clip.resolve())
    assert not player.playing


@pytest.mark.gui
def test_a_clip_that_ends_normally_is_not_cut_by_the_watchdog(qtbot, tmp_path):
    from perceptual.gui import player as player_module

    view = player_module.VideoView()
    qtbot.addWidget(view)
    player = player_module.ClipPlayer(view)
    clip = write_recording(tmp_path / "clip.mp4", n_frames=10)
    reports = []
    player.finished.connect(reports.append)
    player.play(clip)
    qtbot.waitUntil(lambda: bool(reports), timeout=20000)
    assert len(reports) == 1 and not player._watchdog.isActive()
