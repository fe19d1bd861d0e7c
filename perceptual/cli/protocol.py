"""``avhead protocol``: start a protocol from a template, list the templates, check a protocol.

avhead protocol new terissi2011 -o study/test.toml
avhead protocol list
avhead protocol check study/test.toml [--strict]
"""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 130


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from avhead.cli import common_options

    parser = subparsers.add_parser(
        "protocol",
        parents=[common_options()],
        help="start, list and check experiment protocols (TOML)",
        description="Work with experiment protocols (schema: docs/protocols.md).",
    )
    sub = parser.add_subparsers(dest="protocol_command", metavar="ACTION", required=True)
    check = sub.add_parser(
        "check",
        parents=[common_options()],
        help="validate a protocol file and print what it plans",
        description=(
            "Validate a protocol file: every problem is reported with the field, what was "
            "expected and what was found (exit code 2). Files the protocol refers to that do "
            "not exist are listed as warnings (errors with --strict)."
        ),
    )
    check.add_argument("file", metavar="FILE", help="protocol TOML file")
    check.add_argument(
        "--strict",
        action="store_true",
        help="treat missing referenced files (tokens, model, corpus) as errors",
    )
    check.set_defaults(func=run)
    new = sub.add_parser(
        "new",
        parents=[common_options()],
        help="write a new protocol file from a packaged template",
        description=(
            "Copy one of avhead's protocol templates (terissi2011: the paper's 27 CV syllables; "
            "grid-letters: GRID s1 letter words) to a file of yours. Then edit its [tokens] and "
            "[model] paths (relative to the new file) and run 'avhead protocol check'."
        ),
    )
    new.add_argument("template", metavar="TEMPLATE", help="template name ('avhead protocol list')")
    new.add_argument("-o", "--output", required=True, metavar="FILE", help="new protocol (.toml)")
    new.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    new.set_defaults(func=run_new)
    listing = sub.add_parser(
        "list",
        parents=[common_options()],
        help="list the packaged protocol templates",
        description="List avhead's protocol templates with their descriptions.",
    )
    listing.set_defaults(func=run_list)
    return parser


def run_new(args: argparse.Namespace) -> int:
    from perceptual.templates import write_template

    out = write_template(args.template, args.output, force=args.force)
    print(
        f"wrote {out} from template {args.template}: edit its [tokens] and [model] paths, "
        f"then run 'avhead protocol check {out}'"
    )
    return 0


def run_list(args: argparse.Namespace) -> int:
    from perceptual.protocol import load_protocol
    from perceptual.templates import template_names, template_path

    for name in template_names():
        print(f"{name:<16} {load_protocol(template_path(name)).description}")
    return 0


def run(args: argparse.Namespace) -> int:
    from perceptual.errors import ProtocolError
    from perceptual.protocol import load_protocol

    protocol = load_protocol(args.file)
    r = protocol.response
    kind = f"grid {len(r.rows)} x {len(r.columns)}" if r.rows else f"list of {len(r.labels)} labels"
    lines = [
        f"protocol {protocol.name} ({args.file}) is valid",
        f"  sha256        {protocol.sha256}",
        f"  responses     {kind}: {' '.join(r.text(lab) for lab in r.labels)}",
        f"  conditions    {', '.join(protocol.conditions)}",
        f"  SNRs (dB)     {', '.join(f'{s:g}' for s in protocol.snrs_db)}",
        f"  trials        {protocol.n_main_trials} per participant with one token per label "
        f"(x{protocol.repetitions} repetitions), {protocol.practice_trials} practice",
        f"  participants  {protocol.participants} planned",
        f"  noise         {protocol.noise.type}, SNR on {protocol.noise.snr_reference}, "
        f"{protocol.noise.level_reference} at {protocol.noise.level_dbfs:g} dBFS",
        f"  output        {protocol.output.width}x{protocol.output.height} at "
        f"{protocol.output.fps:g} fps",
    ]
    a = protocol.adaptive
    if protocol.is_adaptive and a is not None:
        rule = (
            f"{a.down}-down 1-up, steps {a.initial_step_db:g} then {a.step_db:g} dB down, "
            f"x{a.up_ratio:.3g} up"
            if a.method == "updown"
            else "QUEST+ over threshold and spread "
            f"({', '.join(f'{x:g}' for x in a.quest_spreads_db)} dB)"
        )
        stop = f"{a.max_trials} trials" + (
            f" or {a.stop_reversals} reversals" if a.stop_reversals else ""
        )
        lines[4] = (
            f"  SNR grid (dB) {a.min_snr_db:g} to {a.max_snr_db:g} in {a.snr_step_db:g} dB steps"
        )
        lines[5] = (
            f"  adaptive      one track per condition, interleaved; {rule}; target "
            f"{a.target:g} (guess 1/{len(r.labels)}); start {a.start_snr_db:g} dB; "
            f"stop after {stop}"
            f"; at most {protocol.n_main_trials} main trials, {protocol.practice_trials} practice"
        )
    if protocol.tokens is not None:
        lines.append(f"  tokens        {protocol.tokens.source} from {protocol.tokens.path}")
    if protocol.head.given:
        lines.append(f"  head          {protocol.head.name}")
    if protocol.model.given:
        lines.append(f"  model         {protocol.model.path}")
    print("\n".join(lines))

    missing = []
    refs = []
    if protocol.tokens is not None and protocol.tokens.path:
        refs.append(("tokens.path", protocol.tokens.path))
    if protocol.tokens is not None and protocol.tokens.corpus:
        refs.append(("tokens.corpus", protocol.tokens.corpus))
    if protocol.model.given:
        refs.append(("model.path", protocol.model.path))
    if protocol.head.calibration:
        refs.append(("head.calibration", protocol.head.calibration))
    for field, value in refs:
        path = protocol.resolve_path(value)
        if not path.exists():
            missing.append(f"{field} = {value!r} ({path}) does not exist")
    if missing and args.strict:
        raise ProtocolError(f"{args.file}: " + "; ".join(missing))
    for m in missing:
        print(f"warning: {m}")
    return 0
