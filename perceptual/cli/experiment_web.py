"""``avhead experiment web|serve|import``: the experiment online (``docs/online.md``)."""

from __future__ import annotations

import argparse

__all__ = ["add_parsers", "ACTIONS"]


def add_parsers(sub, common_options) -> None:
    p_web = sub.add_parser(
        "web",
        help="write the experiment as a self-contained jsPsych site",
        description=(
            "Turn a stimulus set and its protocol into a static jsPsych 8 site (jsPsych copied "
            "from npm, no CDN): participant fields, screening, instructions, practice, trials, "
            "breaks, end. Serve it with 'avhead experiment serve' or host it on JATOS/Pavlovia."
        ),
        parents=[common_options()],
    )
    p_web.add_argument("stimuli", metavar="STIMULI", help="stimulus-set folder")
    p_web.add_argument("-o", "--output", required=True, metavar="SITE", help="site folder to write")
    p_web.add_argument("--protocol", metavar="P", help="protocol TOML (default: the manifest's)")
    p_web.add_argument(
        "--fixation-ms", type=int, default=500, metavar="MS", help="fixation cross (%(default)s)"
    )
    p_web.add_argument("--force", action="store_true", help="replace an existing site folder")
    p_web.set_defaults(func=_web)

    p_serve = sub.add_parser(
        "serve",
        help="serve a site on 127.0.0.1 and store every posted trial",
        description=(
            "Serve a site built by 'avhead experiment web' and commit each trial the browser "
            "posts to the response store (durably, before the page moves on)."
        ),
        parents=[common_options()],
    )
    p_serve.add_argument("site", metavar="SITE", help="site folder")
    p_serve.add_argument(
        "-o", "--store", default="responses.sqlite", metavar="FILE",
        help="response store (SQLite; created if absent; default: %(default)s)",
    )  # fmt: skip
    p_serve.add_argument(
        "--host", default="127.0.0.1",
        help="address to listen on (default: %(default)s, loopback; put a lab web server in "
        "front for remote participants, docs/online.md)",
    )  # fmt: skip
    p_serve.add_argument(
        "--port", type=int, default=8000, help="port (0 = any free one; default: %(default)s)"
    )
    p_serve.set_defaults(func=_serve)

    p_imp = sub.add_parser(
        "import",
        help="read jsPsych data (JATOS, Pavlovia, a download) into the response store",
        description=(
            "Read the JSON or CSV data the site saved on a hosting platform into a response "
            "store, checked against the stimulus manifest's digest and each participant's "
            "planned trial order."
        ),
        parents=[common_options()],
    )
    p_imp.add_argument("file", metavar="FILE", help="jsPsych data (.json or .csv)")
    p_imp.add_argument(
        "--stimuli", required=True, metavar="DIR", help="the stimulus set or the site it built"
    )
    p_imp.add_argument(
        "-o", "--store", default="responses.sqlite", metavar="FILE",
        help="response store (created if absent; default: %(default)s)",
    )  # fmt: skip
    p_imp.set_defaults(func=_import)


def _web(args: argparse.Namespace) -> None:
    from perceptual.web.site import build_site

    out = build_site(
        args.stimuli, args.output, protocol=args.protocol, fixation_ms=args.fixation_ms,
        force=args.force,
    )  # fmt: skip
    print(f"{out} (serve it: avhead experiment serve {out} -o responses.sqlite)")


def _serve(args: argparse.Namespace) -> None:
    from avhead.errors import ConfigError
    from perceptual.web.server import serve

    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port must be within 0..65535, got {args.port}")
    serve(args.site, args.store, host=args.host, port=args.port)


def _import(args: argparse.Namespace) -> None:
    from perceptual.web.importer import import_jspsych

    summary = import_jspsych(args.file, stimuli=args.stimuli, store=args.store)
    print(summary)


ACTIONS = {"web": _web, "serve": _serve, "import": _import}
