"""The audio feature configuration: every analysis choice, explicit and serialisable."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from avhead.errors import ConfigError
from avhead.validation import check_int, check_number

__all__ = ["FeatureConfig"]


@dataclass(frozen=True)
class FeatureConfig:
    """How speech becomes the audio observations o_a (see ``docs/features.md``).

    Parameters
    ----------
    sample_rate : int
        Feature sample rate in Hz; audio is resampled to it (11025 Hz as in the paper).
    n_mfcc : int
        Number of cepstral coefficients kept, *excluding* c0 (the paper's 11 non-DC MFCCs).
    context : int
        Frames of context t_c on each side: o_at = [a_{t-tc} ... a_{t+tc}].
    window_s : float
        Analysis window length in seconds. One window per video frame, centred on the
        frame's interval; 40 ms covers a 25 fps frame exactly and overlaps neighbours at 30 fps.
    window : str
        Window function (a :func:`scipy.signal.get_window` name).
    n_fft : int or None
        FFT size; ``None`` is the smallest power of two holding the window (512 at 11025 Hz).
    n_mels : int
        Number of mel bands.
    fmin, fmax : float
        Frequency range of the mel filter bank in Hz; ``fmax=None`` is the Nyquist frequency.
    htk : bool
        HTK mel scale (``True``) or Slaney's (``False``, librosa's default).
    preemphasis : float
        First-order pre-emphasis coefficient (y[n] - p y[n-1]); 0 disables it.
    lifter : float
        Cepstral liftering parameter (0: none). Standardisation cancels any per-coefficient
        scaling, so it matters only for unstandardised use.
    log_floor : float
        Floor on mel band power before the logarithm (silence gives finite features).
    """

    sample_rate: int = 11025
    n_mfcc: int = 11
    context: int = 3
    window_s: float = 0.040
    window: str = "hamming"
    n_fft: int | None = None
    n_mels: int = 26
    fmin: float = 0.0
    fmax: float | None = None
    htk: bool = False
    preemphasis: float = 0.97
    lifter: float = 0.0
    log_floor: float = 1e-10

    def __post_init__(self) -> None:
        check_int("FeatureConfig.sample_rate", self.sample_rate, minimum=1000)
        check_int("FeatureConfig.n_mfcc", self.n_mfcc, minimum=1)
        check_int("FeatureConfig.context", self.context, minimum=0)
        check_int("FeatureConfig.n_mels", self.n_mels, minimum=2)
        if self.n_mfcc + 1 > self.n_mels:
            raise ConfigError(
                f"FeatureConfig.n_mfcc + 1 (c0 is dropped) must be <= n_mels={self.n_mels}, "
                f"got n_mfcc={self.n_mfcc}"
            )
        check_number("FeatureConfig.window_s", self.window_s, above=0)
        if self.window_samples < 16:
            raise ConfigError(
                f"FeatureConfig.window_s={self.window_s} s is {self.window_samples} samples at "
                f"{self.sample_rate} Hz; expected at least 16"
            )
        if self.n_fft is not None:
            check_int("FeatureConfig.n_fft", self.n_fft, minimum=16)
            if self.n_fft < self.window_samples:
                raise ConfigError(
                    f"FeatureConfig.n_fft={self.n_fft} is shorter than the window "
                    f"({self.window_samples} samples); expected n_fft >= window length"
                )
        if not isinstance(self.window, str) or not self.window:
            raise ConfigError(f"FeatureConfig.window must be a window name, got {self.window!r}")
        check_number("FeatureConfig.fmin", self.fmin, minimum=0)
        nyquist = self.sample_rate / 2
        if self.fmax is not None:
            check_number("FeatureConfig.fmax", self.fmax, above=0)
            if self.fmax > nyquist:
                raise ConfigError(
                    f"FeatureConfig.fmax={self.fmax} Hz exceeds the Nyquist frequency "
                    f"{nyquist} Hz of sample_rate={self.sample_rate}"
                )
        if self.fmin >= (self.fmax if self.fmax is not None else nyquist):
            raise ConfigError(
                f"FeatureConfig.fmin={self.fmin} Hz must be below fmax "
                f"({self.fmax if self.fmax is not None else nyquist} Hz)"
            )
        if not isinstance(self.htk, bool):
            raise ConfigError(f"FeatureConfig.htk must be true or false, got {self.htk!r}")
        check_number("FeatureConfig.preemphasis", self.preemphasis, minimum=0, below=1)
        check_number("FeatureConfig.lifter", self.lifter, minimum=0)
        check_number("FeatureConfig.log_floor", self.log_floor, above=0)
        try:
            self.window_function(self.window_samples)
        except (ValueError, TypeError) as exc:
            raise ConfigError(
                f"FeatureConfig.window={self.window!r} is not a window scipy knows ({exc})"
            ) from exc

    # ------------------------------------------------------------------ derived values

    @property
    def n_audio(self) -> int:
        """Dimension of o_a: n_mfcc * (2 * context + 1)."""
        return self.n_mfcc * (2 * self.context + 1)

    @property
    def window_samples(self) -> int:
        """Window length in samples at ``sample_rate``."""
        return self.window_length(self.sample_rate)

    def window_length(self, sr: float) -> int:
        """Window length in samples at sample rate ``sr``."""
        return max(1, round(self.window_s * sr))

    def fft_size(self, sr: float) -> int:
        """The FFT size used at sample rate ``sr``."""
        if self.n_fft is not None:
            return max(self.n_fft, self.window_length(sr))
        return 1 << (self.window_length(sr) - 1).bit_length()

    def window_function(self, n: int):
        """The analysis window of length ``n`` (periodic, as librosa's STFT uses).

        The cosine-sum windows (hann, hamming, blackman, boxcar) are computed in NumPy; any
        other :func:`scipy.signal.get_window` name imports scipy.signal (about a second).
        """
        from avhead.features._dsp import COSINE_WINDOWS, cosine_window

        if self.window in COSINE_WINDOWS:
            return cosine_window(self.window, n)
        from scipy.signal import get_window

        return get_window(self.window, n, fftbins=True)

    # ------------------------------------------------------------------ serialisation

    def to_dict(self) -> dict[str, Any]:
        """Every field, JSON-compatible (saved models store this)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Any) -> FeatureConfig:
        """Inverse of :meth:`to_dict`; missing fields take their defaults, unknown ones fail."""
        if not isinstance(d, dict):
            raise ConfigError(f"feature configuration must be a mapping, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(
                f"unknown feature configuration field(s) {', '.join(map(repr, unknown))}; "
                f"expected some of {', '.join(sorted(names))}"
            )
        return cls(**d)
