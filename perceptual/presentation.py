"""Measured presentation: each clip's sound found in a recording of what the device played.

:class:`MonitorSyncMeter` holds a :class:`perceptual.pulse.MonitorRecorder` running on the sound
server's monitor of the output (PulseAudio: ``<sink>.monitor``) and, per trial, finds where the
clip's own audio track (decoded with PyAV, aligned to the video timeline, resampled to the
recording's rate) starts in the recording, by cross-correlation
(:func:`perceptual.synctest.audio_lag`). That gives the wall time of the clip's audio origin
(the instant its timeline's 0 was played); the player gives the video origin (paint time of each
frame minus its timestamp, median over the clip). Then, per trial,

- ``av_offset_ms`` = video origin − audio origin (positive: the picture runs behind the sound);
- ``clip_onset_ms`` = the later of the two origins − the trial onset (the clip is on when both
  its picture and its sound have started).

A monitor records what the sound server sent to the device, not what came out of a loudspeaker:
the device's own output latency is not in it (use a photodiode and a microphone for that,
``avhead experiment sync-analyse``).
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

import numpy as np

__all__ = ["MonitorSyncMeter", "clip_reference"]

_log = logging.getLogger(__name__)


def clip_reference(path: str | Path, rate: int) -> np.ndarray:
    """A clip's audio, mono, aligned to its first video frame, at ``rate`` Hz.

    Parameters
    ----------
    path : str or Path
        The clip (a video with sound).
    rate : int
        The sample rate of the result (the recording's), Hz.

    Returns
    -------
    ndarray, shape (n_samples,)
        Sample 0 is the time of the clip's first video frame.
    """
    from avhead.video import read_audio

    audio, clip_rate = read_audio(path, align_to_video=True)
    mono = audio.mean(axis=1).astype(np.float64)
    if clip_rate != rate:
        from math import gcd

        from scipy.signal import resample_poly

        g = gcd(int(rate), int(clip_rate))
        mono = resample_poly(mono, rate // g, clip_rate // g)
    return mono


class MonitorSyncMeter:
    """Measure each trial's clip onset and audio-video offset (see the module docstring).

    Parameters
    ----------
    recorder : MonitorRecorder
        The running recorder of the output's monitor.
    min_correlation : float, optional
        Below this normalised correlation the clip's sound counts as not found.
    wait_s : float, optional
        How long :meth:`measure` waits for the recording to cover the clip.
    """

    def __init__(self, recorder, *, min_correlation: float = 0.5, wait_s: float = 2.0) -> None:
        self.recorder = recorder
        self.min_correlation = float(min_correlation)
        self.wait_s = float(wait_s)
        self._refs: dict[str, np.ndarray] = {}
        #: one dict per measured trial (path, lag, correlation, origins), for benchmarks
        self.log: list[dict] = []

    def reference(self, path: str) -> np.ndarray:
        if path not in self._refs:
            self._refs[path] = clip_reference(path, self.recorder.rate)
        return self._refs[path]

    def measure(self, report):
        """``report`` (a :class:`~perceptual.gui.player.PlaybackReport`) with measured
        ``onset_ms`` and ``av_offset_ms`` (unchanged when the clip's sound is not found)."""
        if report.t_play_s is None or report.video_origin_s is None:
            return report
        rec = self.recorder
        rate = rec.rate
        ref = self.reference(report.path)
        start = int(rec.sample_at(report.t_play_s - 0.1))
        stop = start + ref.size + int(1.0 * rate)
        rec.wait_for(stop, timeout_s=self.wait_s)
        segment = rec.samples(start, stop).mean(axis=1)
        if segment.size < ref.size or not np.any(ref):
            return report
        from perceptual.synctest import audio_lag

        lag, corr = audio_lag(ref, segment)
        entry = {"path": report.path, "lag_samples": lag, "correlation": corr}
        self.log.append(entry)
        if corr < self.min_correlation:
            _log.warning(
                "clip %s: its sound was not found in the monitor (r = %.2f)", report.path, corr
            )
            return report
        audio0 = rec.time_of(start + lag)
        video0 = report.video_origin_s
        av = (video0 - audio0) * 1000.0
        onset = (max(video0, audio0) - report.t_play_s) * 1000.0
        entry.update(
            av_offset_ms=av,
            clip_onset_ms=onset,
            qt_av_offset_ms=report.av_offset_ms,
            qt_onset_ms=report.onset_ms,
            audio_onset_ms=(audio0 - report.t_play_s) * 1000.0,
            video_onset_ms=(video0 - report.t_play_s) * 1000.0,
        )
        return replace(report, onset_ms=onset, av_offset_ms=av, measured_by="monitor")

    def summary(self) -> dict:
        """Median and range of the measured offsets and onsets (for the session record)."""
        done = [e for e in self.log if "av_offset_ms" in e]
        if not done:
            return {"n": 0, "n_missed": len(self.log)}
        av = np.array([e["av_offset_ms"] for e in done])
        onset = np.array([e["clip_onset_ms"] for e in done])
        return {
            "n": len(done),
            "n_missed": len(self.log) - len(done),
            "av_offset_median_ms": float(np.median(av)),
            "av_offset_max_abs_ms": float(np.abs(av).max()),
            "clip_onset_median_ms": float(np.median(onset)),
            "clip_onset_max_ms": float(onset.max()),
            "source": self.recorder.source,
        }
