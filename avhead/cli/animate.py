"""``avhead animate SPEECH --head HEAD (--model M | --params P) -o talk.mp4``: a talking head."""

from __future__ import annotations

import argparse

from avhead.cli import common_options
from avhead.validation import check_number

__all__ = ["add_parser", "run", "parse_size"]

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 100


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)``."""
    from avhead.errors import ConfigError

    parts = text.lower().split("x")
    try:
        width, height = (int(parts[0]), int(parts[1])) if len(parts) == 2 else (0, 0)
    except ValueError:
        width = height = 0
    if width <= 0 or height <= 0:
        raise ConfigError(f"--size must look like 640x480, got {text!r}")
    if width % 2 or height % 2:
        raise ConfigError(f"--size must be even in both directions (H.264), got {text!r}")
    return width, height


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "animate",
        parents=[common_options()],
        help="speech (or given Candide-3 parameters) -> talking textured head -> mp4",
        description=(
            "Animate a 3D head: the speech is turned into Candide-3 mouth parameters by a "
            "trained speech-to-visual model (--model, HMM inversion), or the parameters are "
            "read from a CSV (--params: a time column and Candide-3 unit columns, as 'avhead "
            "track' and 'avhead invert' write); Candide-3 drives the head through its rig and "
            "the rendered frames are written to an mp4 with the speech."
        ),
    )
    parser.add_argument(
        "speech",
        nargs="?",
        metavar="SPEECH",
        help="sound file or video with the speech (optional with --params: then silent)",
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--model", metavar="M", help="speech-to-visual model (.avhmm)")
    source.add_argument("--params", metavar="CSV", help="Candide-3 parameters per frame")
    parser.add_argument(
        "--head",
        required=True,
        metavar="HEAD",
        help="head file (glTF/GLB, OBJ, PLY) or reference head (lee-perry-smith, ict-facekit)",
    )
    parser.add_argument(
        "--calibration",
        metavar="C",
        help="calibration JSON or rig file (default: an automatic calibration, cached)",
    )
    parser.add_argument(
        "--texture",
        metavar="IMAGE",
        help="colour texture for a head file whose texture is a separate image",
    )
    parser.add_argument("-o", "--output", required=True, metavar="MP4", help="output video")
    parser.add_argument("--size", default="640x480", help="frame size WIDTHxHEIGHT (640x480)")
    parser.add_argument(
        "--fps",
        type=float,
        default=None,
        help="frame rate (default: the model's, or the parameter file's time step)",
    )
    parser.add_argument(
        "--wireframe",
        action="store_true",
        help="draw the animated Candide-3 over the head (diagnostics)",
    )
    parser.add_argument(
        "--drive",
        choices=("retarget", "blendshapes"),
        default=None,
        help="retarget: Candide-3's projection + interpolation rule (the paper's; the default "
        "unless the calibration says otherwise); blendshapes: the head's own ARKit morph "
        "targets (a glTF head with targetNames, or ict-facekit), solved for from the units",
    )
    parser.add_argument(
        "--export",
        nargs="?",
        const="all",
        default=None,
        metavar="FORMATS",
        help="also write, beside the output: csv (STEM_arkit.csv, Live Link Face columns), json "
        "(STEM_arkit.json), glb (STEM.glb, morph targets + weight animation), wav (STEM.wav, "
        "the speech); 'all' (the default with no value) or a comma-separated list",
    )
    parser.add_argument(
        "--no-video",
        action="store_true",
        help="write only the --export files, not the mp4 (-o still names them)",
    )
    parser.add_argument(
        "--smoothness",
        type=float,
        default=0.0,
        help="temporal smoothness of the ARKit weights (0: each frame on its own; 1: strong)",
    )
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    import logging
    import time
    from pathlib import Path

    import numpy as np

    from avhead.errors import ConfigError

    log = logging.getLogger("avhead.animate")
    t0 = time.perf_counter()
    size = parse_size(args.size)
    out = Path(args.output)
    if out.is_dir():
        raise ConfigError(f"output {out} is a folder: expected an .mp4 file name")
    if out.suffix.lower() != ".mp4":
        raise ConfigError(f"output {out}: expected an .mp4 file name")
    if args.fps is not None:
        check_number("--fps", args.fps, above=0)
    check_number("--smoothness", args.smoothness, minimum=0)
    from avhead.export.talk import parse_formats

    formats = parse_formats(args.export)
    if args.no_video and not formats:
        raise ConfigError("--no-video writes nothing without --export")
    if "wav" in formats and args.speech is None:
        if args.export not in (None, "all"):
            raise ConfigError("--export wav needs the SPEECH file")
        formats = tuple(f for f in formats if f != "wav")
    if not args.no_video:  # overlaps pyrender's import with reading and inverting the speech
        from avhead.face.render import import_renderer_in_background

        import_renderer_in_background()
    audio = rate = None
    if args.speech is not None:
        from avhead.features import load_audio

        audio, rate = load_audio(args.speech)
    from avhead.face.animation import get_rig, read_params_csv, write_talking_head

    if args.params:
        times, params, names = read_params_csv(args.params)
        if args.fps is not None:
            fps = float(args.fps)
        elif len(times) > 1:
            fps = float(1.0 / np.median(np.diff(times)))
        else:
            raise ConfigError(
                f"{args.params}: one row of parameters: give the frame rate with --fps"
            )
    else:
        if audio is None:
            raise ConfigError("--model needs the SPEECH file to animate")
        try:
            from avhead.model import load_model
        except ImportError as exc:
            raise ConfigError(
                f"--model needs avhead.model, which is not available ({exc})"
            ) from exc
        model = load_model(args.model)
        fps = float(args.fps) if args.fps is not None else float(model.fps)
        params = model.visual_from_audio(audio, sample_rate=rate, fps=fps)
        names = tuple(model.visual_names)
    rig = get_rig(args.head, calibration=args.calibration, texture=args.texture)
    drive_name = args.drive or str(rig.calibration.options.get("drive", "retarget"))
    drive = drive_name
    if drive == "blendshapes":
        from avhead.retarget.arkit import BlendshapeDrive

        drive = BlendshapeDrive(rig, smoothness=args.smoothness, units=names)
        worst = max(max(r.values()) for r in drive.solver.residual_.values())
        log.info(
            "blendshape fit on %s: largest relative residual per unit %.2f", rig.head.source, worst
        )
    seconds = len(params) / fps
    if not args.no_video:
        write_talking_head(
            out,
            params,
            names=names,
            rig=rig,
            fps=fps,
            size=size,
            audio=audio,
            sample_rate=rate,
            wireframe=args.wireframe,
            drive=drive,
        )
        print(
            f"wrote {out}: {len(params)} frames at {fps:g} fps ({seconds:.2f} s), "
            f"{size[0]}x{size[1]}, head {rig.head.source}, units {', '.join(names)}, "
            f"drive {drive_name}"
        )
    if formats:
        from avhead.export.talk import export_animation, read_head_rotation

        rotation = read_head_rotation(args.params, len(params)) if args.params else None
        written = export_animation(
            out,
            params=params,
            names=names,
            rig=rig,
            fps=fps,
            formats=formats,
            audio=audio,
            sample_rate=rate,
            drive=drive_name,
            smoothness=args.smoothness,
            head_rotation=rotation,
            blendshape_drive=None if isinstance(drive, str) else drive,
        )
        for fmt, path in written.items():
            print(f"wrote {path} ({fmt})")
    log.info("animated %d frames in %.1f s", len(params), time.perf_counter() - t0)
    return 0
