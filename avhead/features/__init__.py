"""Audio features: speech → frame-synchronous MFCCs with context → o_a (see docs/features.md).

Everything is importable from here::

    from avhead.features import FeatureConfig, load_audio, audio_features, Standardization

    y, sr = load_audio("speech.wav")                       # or the audio track of a video
    o_a = audio_features(y, sr=sr, fps=25, config=FeatureConfig(context=3))   # (n_frames, 77)
    std = Standardization.fit(o_a_train)                   # stored with the model
    z = std.apply(o_a)
"""

from avhead.features.config import FeatureConfig
from avhead.features.io import load_audio, resample, validate_waveform
from avhead.features.mfcc import (
    DEFAULT_CONFIG,
    audio_features,
    frame_times,
    mfcc_frames,
    n_video_frames,
    stack_context,
    window_starts,
)
from avhead.features.standardization import Standardization

__all__ = [
    "FeatureConfig",
    "DEFAULT_CONFIG",
    "load_audio",
    "mfcc_frames",
    "stack_context",
    "audio_features",
    "Standardization",
    "n_video_frames",
    "frame_times",
    "window_starts",
    "resample",
    "validate_waveform",
]
