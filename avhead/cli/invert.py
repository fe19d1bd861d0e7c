"""``avhead invert``: estimate visual parameters from speech with a trained model."""

from __future__ import annotations

import argparse

from avhead.cli import common_options
from avhead.cli.options import add_conversion_options, conversion_from_args

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 60


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "invert",
        parents=[common_options()],
        help="estimate visual (mouth) parameters from speech with a model",
        description=(
            "Read speech (a sound file or the audio track of a video), compute audio features "
            "and convert them to visual parameters with an .avhmm model. Writes a CSV with a "
            "time column (start of each frame, seconds) and one column per visual parameter."
        ),
    )
    p.add_argument("audio", metavar="SPEECH", help="sound file (WAV, FLAC...) or video")
    p.add_argument("--model", required=True, metavar="MODEL", help="model file (.avhmm)")
    p.add_argument("-o", "--output", required=True, metavar="CSV", help="output CSV file")
    p.add_argument("--fps", type=float, default=None, help="frame rate (default: the model's)")
    add_conversion_options(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    import io
    from pathlib import Path

    import numpy as np

    from avhead._atomic import atomic_write_text
    from avhead.errors import ConfigError
    from avhead.features import load_audio
    from avhead.model import load_model

    out = Path(args.output)
    if out.is_dir():
        raise ConfigError(f"output {out} is a folder: expected a CSV file name")
    if args.fps is not None and not (np.isfinite(args.fps) and args.fps > 0):
        raise ConfigError(f"--fps must be a positive number, got {args.fps}")
    conversion = conversion_from_args(args)
    model = load_model(args.model)
    y, sr = load_audio(args.audio)
    fps = model.fps if args.fps is None else args.fps
    visual = model.visual_from_audio(
        y,
        sample_rate=sr,
        fps=fps,
        conversion=conversion,
    )
    times = np.arange(len(visual)) / fps
    buf = io.StringIO()
    buf.write(",".join(["time_s", *model.visual_names]) + "\n")
    np.savetxt(buf, np.column_stack([times, visual]), delimiter=",", fmt="%.6g")
    atomic_write_text(out, buf.getvalue())
    print(
        f"wrote {out}: {len(visual)} frames at {fps:g} fps ({len(visual) / fps:.2f} s), "
        f"{', '.join(model.visual_names)} by {args.method}"
    )
    return 0
