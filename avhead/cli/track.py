"""``avhead track``: track Candide-3 through a video and write the per-frame parameters."""

from __future__ import annotations

import argparse

from avhead.cli import common_options

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 30


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "track",
        parents=[common_options()],
        help="track the face in a video: pose and mouth units per frame (CSV)",
        description=(
            "Track the Candide-3 face model through a video with the appearance-based tracker "
            "and write one CSV row per frame: time (s), rx ry rz (radians), scale (pixels per "
            "Candide-3 unit), tx ty (pixels), the animation units, the texture residual and "
            "the lost flag. --overlay writes an mp4 with the fitted mesh drawn on the video "
            "(audio kept) to judge the fit."
        ),
    )
    parser.add_argument("clip", help="the video (any container FFmpeg reads, e.g. GRID .mpg)")
    parser.add_argument("-o", "--output", required=True, help="CSV file to write")
    parser.add_argument("--overlay", metavar="MP4", help="also write the video with the mesh")
    parser.add_argument(
        "--overlay-scale",
        type=int,
        default=2,
        metavar="K",
        help="enlarge the overlay video K times (default 2)",
    )
    parser.add_argument(
        "--units",
        default=None,
        metavar="A,B,...",
        help="animation units to track (default AUV0,AUV11,AUV2,AUV14)",
    )
    parser.add_argument(
        "--person",
        metavar="NPZ",
        help="person model (shape + neutral texture) from --save-person on another clip",
    )
    parser.add_argument("--save-person", metavar="NPZ", help="write the person model used")
    parser.add_argument(
        "--texture-width", type=int, default=None, help="reference texture width in pixels"
    )
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    import dataclasses
    from pathlib import Path

    from avhead.errors import ConfigError
    from avhead.tracking import PersonModel, TrackerConfig, draw_overlay, track_video
    from avhead.video import VideoWriter, probe, read_audio

    changes = {}
    if args.units is not None:
        units = tuple(u.strip() for u in args.units.split(",") if u.strip())
        if not units:
            raise ConfigError(f"--units: expected comma-separated unit names, got {args.units!r}")
        changes["units"] = units
    if args.texture_width is not None:
        changes["texture_width"] = args.texture_width
    config = dataclasses.replace(TrackerConfig(), **changes)
    if args.overlay_scale < 1 or args.overlay_scale > 8:
        raise ConfigError(f"--overlay-scale must be in 1..8, got {args.overlay_scale}")
    if args.overlay is not None and Path(args.overlay).suffix.lower() != ".mp4":
        raise ConfigError(f"--overlay must name an .mp4 file, got {args.overlay!r}")
    person = PersonModel.load(args.person) if args.person else None
    clip = Path(args.clip)
    show_progress = True

    if args.overlay is None:
        result = track_video(clip, config=config, person=person, progress=show_progress)
    else:
        from avhead.errors import TrackingError, VideoError

        try:
            info = probe(clip)
            audio, rate = read_audio(clip) if info.has_audio else (None, None)
        except VideoError as exc:
            raise TrackingError(f"cannot track {clip}: {exc}") from exc
        k = args.overlay_scale
        size = (info.width * k + (info.width * k) % 2, info.height * k + (info.height * k) % 2)

        def write(frame, state):
            image = draw_overlay(frame, state, scale=k)
            if image.shape[1] != size[0] or image.shape[0] != size[1]:
                import numpy as np

                pad = ((0, size[1] - image.shape[0]), (0, size[0] - image.shape[1]), (0, 0))
                image = np.pad(image, pad, mode="edge")
            writer.write(image)

        with VideoWriter(
            args.overlay, fps=info.fps, size=size, audio=audio, sample_rate=rate
        ) as writer:
            result = track_video(
                clip, config=config, person=person, progress=show_progress, on_frame=write
            )
    result.to_csv(args.output)
    if args.save_person:
        result.person.save(args.save_person)
    n_lost = int(result.lost.sum())
    print(
        f"{clip.name}: {result.n_frames} frames, {n_lost} lost -> {args.output}"
        + (f" (overlay {args.overlay})" if args.overlay else "")
    )
    return 0
