"""``avhead features AUDIO -o feats.npy``: compute the audio observations of one file."""

from __future__ import annotations

import argparse

from avhead.cli import common_options

__all__ = ["add_parser", "run"]

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 20


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "features",
        parents=[common_options()],
        help="frame-synchronous MFCC features of a sound file or a video's audio",
        description=(
            "Read AUDIO (WAV, FLAC, OGG... or any video with an audio track), resample it to the "
            "feature rate and write one row of MFCCs with context per video frame "
            "(shape n_frames x n_mfcc*(2*context+1)), unstandardised."
        ),
    )
    parser.add_argument("audio", metavar="AUDIO", help="sound file or video")
    parser.add_argument(
        "-o", "--output", required=True, metavar="OUT", help="output file: .npy, or .csv (text)"
    )
    parser.add_argument("--fps", type=float, default=25.0, help="video frame rate (default 25)")
    parser.add_argument(
        "--context", type=int, default=None, help="context frames each side (default 3)"
    )
    parser.add_argument(
        "--n-frames",
        type=int,
        default=None,
        help="number of frames (default: the whole video frames the audio spans)",
    )
    parser.add_argument(
        "--config",
        metavar="JSON",
        default=None,
        help="feature configuration as a JSON file or inline JSON object (FeatureConfig fields)",
    )
    parser.set_defaults(func=run)
    return parser


def _load_config(text: str | None, context: int | None):
    import json
    from pathlib import Path

    from avhead.errors import ConfigError
    from avhead.features import FeatureConfig

    fields = {}
    if text:
        source = text
        if not text.lstrip().startswith("{"):
            path = Path(text)
            if not path.is_file():
                raise ConfigError(f"--config {text}: no such file (expected JSON file or object)")
            source = path.read_text(encoding="utf-8")
        try:
            fields = json.loads(source)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"--config {text}: not valid JSON ({exc})") from exc
    if context is not None:
        fields = {**fields, "context": context}
    return FeatureConfig.from_dict(fields)


def run(args) -> int:
    import logging
    from pathlib import Path

    import numpy as np

    from avhead._atomic import atomic_path
    from avhead.errors import ConfigError
    from avhead.features import audio_features, load_audio

    out = Path(args.output)
    if out.suffix.lower() not in (".npy", ".csv"):
        raise ConfigError(f"-o {out}: expected a .npy or .csv file name")
    config = _load_config(args.config, args.context)
    y, sr = load_audio(args.audio)
    o_a = audio_features(y, sr=sr, fps=args.fps, n_frames=args.n_frames, config=config)
    with atomic_path(out) as tmp:
        if out.suffix.lower() == ".npy":
            np.save(tmp, o_a)
        else:
            names = [
                f"c{c}_t{lag:+d}"
                for lag in range(-config.context, config.context + 1)
                for c in range(1, config.n_mfcc + 1)
            ]
            np.savetxt(tmp, o_a, delimiter=",", header=",".join(names), comments="", fmt="%.6g")
    logging.getLogger(__name__).info("features of %s: %s", args.audio, o_a.shape)
    print(
        f"{out}: {o_a.shape[0]} frames x {o_a.shape[1]} features "
        f"({config.n_mfcc} MFCCs x {2 * config.context + 1} frames of context) at {args.fps:g} fps "
        f"from {y.shape[0] / sr:.3f} s of audio at {sr} Hz"
    )
    return 0
