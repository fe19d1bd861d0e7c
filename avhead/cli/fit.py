"""``avhead fit HEAD``: calibrate Candide-3 on a head, interactively (Qt) or automatically."""

from __future__ import annotations

import argparse

from avhead.cli import common_options

__all__ = ["add_parser", "run"]

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 90


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "fit",
        parents=[common_options()],
        help="place and adapt Candide-3 on a head (Qt tool with sliders, or --auto)",
        description=(
            "Open the calibration tool: the head with Candide-3 overlaid and its projected "
            "control points in red, sliders for pose, scale and shape units, save and load. "
            "It starts from --calibration if given, else from an automatic calibration. With "
            "--auto, write the automatic calibration without opening a window. With --rig, "
            "also build and save the rig (the precomputed retargeting operator)."
        ),
    )
    parser.add_argument(
        "head", metavar="HEAD", help="head file or reference head (lee-perry-smith, ict-facekit)"
    )
    parser.add_argument("--calibration", metavar="C", help="calibration JSON to start from")
    parser.add_argument(
        "--texture",
        metavar="IMAGE",
        help="colour texture for a head file whose texture is a separate image",
    )
    parser.add_argument(
        "-o",
        "--output",
        metavar="JSON",
        help="where Save writes (default: HEAD-NAME.calibration.json in the current folder)",
    )
    parser.add_argument("--auto", action="store_true", help="calibrate automatically, no window")
    parser.add_argument("--rig", metavar="NPZ", help="also build the rig and save it here")
    parser.add_argument(
        "--interpolation",
        choices=("barycentric", "paper"),
        default=None,
        help="interpolation rule stored in the calibration (default barycentric)",
    )
    parser.add_argument(
        "--drive",
        choices=("retarget", "blendshapes"),
        default=None,
        help="how animate and the stimulus generator move the head, stored in the calibration: "
        "retarget (the paper's rule, default) or blendshapes (the head's own ARKit morph "
        "targets; the blendshape solver is fitted and its residual per unit printed)",
    )
    parser.add_argument(
        "--screenshot", metavar="PNG", help="render the tool's window to PNG and exit (offscreen)"
    )
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    from pathlib import Path

    from avhead.candide import load_candide
    from avhead.errors import ConfigError
    from avhead.face.calibration import auto_calibrate, load_calibration, save_calibration
    from avhead.face.head import load_head

    head = load_head(args.head, texture=args.texture)
    stem = Path(head.source).stem if Path(head.source).suffix else head.source
    out = Path(args.output) if args.output else Path(f"{stem}.calibration.json")
    if out.is_dir():
        raise ConfigError(f"output {out} is a folder: expected a .json file name")
    if args.rig and not str(args.rig).endswith(".npz"):
        raise ConfigError(f"--rig {args.rig}: expected a .npz file name")
    candide = load_candide()
    if args.calibration:
        calibration = load_calibration(args.calibration)
    else:
        calibration = auto_calibrate(head, candide=candide)
    if args.interpolation:
        calibration = calibration.with_options(interpolation=args.interpolation)
    if args.drive:
        calibration = calibration.with_options(drive=args.drive)
    rig = None
    if args.auto:
        if calibration.options.get("drive") == "blendshapes":
            rig = _report_blendshapes(head, calibration, candide)
        else:
            from avhead.retarget import prepare_head

            prepare_head(head, calibration, candide)  # the check animate makes: both must agree
        save_calibration(calibration, out)
        print(f"wrote {out}: {calibration.fit.get('method', 'auto')} calibration of {head.source}")
    else:
        from avhead.face.fit_window import run_fit_tool

        screenshot = Path(args.screenshot) if args.screenshot else None
        code = run_fit_tool(head, calibration, output=out, candide=candide, screenshot=screenshot)
        if code:
            return code
        if screenshot is not None:
            print(f"wrote {screenshot}")
        if not out.exists():
            return 0
        calibration = load_calibration(out)
        if calibration.options.get("drive") == "blendshapes":
            rig = _report_blendshapes(head, calibration, candide)
    if args.rig:
        from avhead.retarget import build_rig

        rig = rig or build_rig(head, calibration, candide=candide)
        rig.save(args.rig)
        print(f"wrote {args.rig}: {rig.head.n_vertices} vertices, {rig.operator.nnz} weights")
    return 0


def _report_blendshapes(head, calibration, candide):
    """Build the rig, fit the ARKit solver on the head's own blendshapes, print its residuals."""
    from avhead.retarget import build_rig
    from avhead.retarget.arkit import BlendshapeDrive

    rig = build_rig(head, calibration, candide=candide)
    drive = BlendshapeDrive(rig)
    print(
        f"{head.source}: driven through {len(drive.names)} of its ARKit blendshapes "
        f"({', '.join(drive.names)}); mouth region {len(drive.solver.region_)} vertices"
    )
    for unit, res in drive.solver.residual_.items():
        weights = drive.solver.weights_per_unit_[unit]
        top = sorted(weights.items(), key=lambda kv: -kv[1])[:3]
        print(
            f"  {unit}: relative residual {res['+0.5']:.3f} at +0.5, {res['-0.5']:.3f} at -0.5; "
            f"+0.5 -> {', '.join(f'{n} {w:.2f}' for n, w in top) or 'no shape'}"
        )
    return rig
