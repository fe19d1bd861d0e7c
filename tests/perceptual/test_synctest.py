"""Flash-and-click analysis on synthetic two-channel recordings with known offsets (±1 ms)."""

from __future__ import annotations

import numpy as np
import pytest
import soundfile as sf

from avhead.cli import main
from avhead.errors import ConfigError
from perceptual.synctest import analyse_recording, audio_lag, first_onset, onsets
from tests.perceptual.test_store import _session

RATE = 48000


def recording(offsets_ms, *, rate=RATE, seed=0, swap=False, gap_s=1.0, diode_tau_ms=1.5):
    """Photodiode (a display's exponential rise, one 40 ms frame, DC and noise) on channel 0,
    microphone (a decaying 3 kHz click in room noise) on channel 1; offset = flash − click."""
    rng = np.random.default_rng(seed)
    n = int(rate * (gap_s * (len(offsets_ms) + 1)))
    t = np.arange(n) / rate
    diode = 0.05 + 0.004 * rng.standard_normal(n)
    mic = 0.01 * rng.standard_normal(n)
    flashes = []
    for i, off in enumerate(offsets_ms):
        flash = gap_s * (i + 0.7) + rng.uniform(0, 0.01)
        click = flash - off / 1000.0
        flashes.append(flash)
        on = (t >= flash) & (t < flash + 0.040)
        decay = (t >= flash + 0.040) & (t < flash + 0.080)
        diode[on] += 0.6 * (1 - np.exp(-(t[on] - flash) / (diode_tau_ms / 1000)))
        diode[decay] += 0.6 * np.exp(-(t[decay] - flash - 0.040) / 0.005)
        c = (t >= click) & (t < click + 0.020)
        tc = t[c] - click
        mic[c] += 0.5 * np.sin(2 * np.pi * 3000 * tc) * np.exp(-tc / 0.004)
    data = np.stack([mic, diode] if swap else [diode, mic], axis=1)
    return data, np.asarray(flashes)


def test_offsets_are_found_to_one_millisecond(rng):
    truth = rng.uniform(-60, 80, size=12)
    data, _ = recording(truth, seed=1)
    result = analyse_recording(data, RATE)
    assert len(result.offsets_ms) == 12 and result.unmatched == 0
    # The flash is where the diode has risen 20 % of the way (tau ln 1.25 = 0.3 ms late here).
    np.testing.assert_allclose(result.offsets_ms, truth, atol=1.0)
    assert result.median_ms == pytest.approx(np.median(truth), abs=1.0)
    assert result.spread_ms == pytest.approx(np.std(truth, ddof=1), abs=0.5)


def test_channels_can_be_swapped_and_a_lost_click_is_counted():
    data, _ = recording([10.0, 20.0, 30.0], seed=2, swap=True)
    result = analyse_recording(data, RATE, photodiode=1, microphone=0)
    np.testing.assert_allclose(result.offsets_ms, [10, 20, 30], atol=1.0)
    far, _ = recording([10.0, 500.0], seed=3, gap_s=2.0)
    result = analyse_recording(far, RATE)
    assert len(result.offsets_ms) == 1 and result.unmatched == 1


def test_bad_recordings_are_refused():
    with pytest.raises(ConfigError, match="expected a two-channel recording"):
        analyse_recording(np.zeros((100, 1)), RATE)
    with pytest.raises(ConfigError, match="microphone channel 5 does not exist"):
        analyse_recording(np.zeros((100, 2)), RATE, microphone=5)
    with pytest.raises(ConfigError, match="channels must differ"):
        analyse_recording(np.zeros((100, 2)), RATE, photodiode=1, microphone=1)
    flat = np.zeros((RATE, 2))
    flat[:, 1] = np.sin(np.arange(RATE))
    with pytest.raises(ConfigError, match="no flash found on the photodiode channel 0"):
        analyse_recording(flat, RATE)


def test_onsets_interpolate_between_samples():
    x = np.zeros(1000)
    x[800:] = 1.0
    x[799] = 0.25  # the 50 % level is crossed 1/3 of the way from sample 799 to 800
    assert first_onset(x, 1000.0) == pytest.approx((799 + 1 / 3) / 1000.0)
    assert onsets(np.zeros(100), 1000.0).size == 0


def test_audio_lag_finds_a_clip_in_a_recording(rng):
    ref = rng.standard_normal(2000) * np.hanning(2000)
    rec = 0.001 * rng.standard_normal(9000)
    rec[3217 : 3217 + 2000] += 0.7 * ref
    lag, corr = audio_lag(ref, rec)
    assert lag == pytest.approx(3217, abs=0.5) and corr > 0.99
    with pytest.raises(ConfigError, match="shorter than the clip audio"):
        audio_lag(ref, rec[:100])


def test_sync_analyse_cli_prints_and_stores(tmp_path, capsys):
    from perceptual.store import ResponseStore

    data, _ = recording([12.0, 14.0, 16.0, 18.0], seed=4)
    wav = tmp_path / "rec.wav"
    sf.write(wav, data, RATE, subtype="PCM_24")
    store_path = tmp_path / "r.sqlite"
    with ResponseStore(store_path) as store:
        session = _session(store, "P07")
    code = main(["experiment", "sync-analyse", str(wav), "--store", str(store_path),
                 "--participant", "P07"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0
    import re

    assert "4 flashes matched (0 without a click)" in out
    assert float(re.search(r"median (-?[\d.]+) ms", out).group(1)) == pytest.approx(15.0, abs=1.0)
    with ResponseStore(store_path, create=False) as store:
        check = store.presentation(session.session)["sync_check"]
    assert check["n"] == 4 and check["median_ms"] == pytest.approx(15.0, abs=1.0)
    assert check["recording"] == "rec.wav"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["missing.wav"], "recording missing.wav does not exist"),
        (["REC", "--store", "x.sqlite"], "--store and --participant go together"),
        (["REC", "--store", "none.sqlite", "--participant", "P01"], "does not exist"),
        (["MONO"], "expected a two-channel recording"),
    ],
)
def test_sync_analyse_cli_errors_are_one_line(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    data, _ = recording([10.0], seed=5)
    sf.write(tmp_path / "rec.wav", data, RATE)
    sf.write(tmp_path / "mono.wav", data[:, 0], RATE)
    args = [{"REC": "rec.wav", "MONO": "mono.wav"}.get(a, a) for a in args]
    assert main(["experiment", "sync-analyse", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("avhead: error: ") and message in err[0]
