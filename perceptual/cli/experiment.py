"""``avhead experiment run|simulate|export|web|serve|import``: the test, in the lab and online."""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 150


def add_parser(subparsers) -> argparse.ArgumentParser:
    from avhead.cli import common_options

    parser = subparsers.add_parser(
        "experiment",
        help="run the forced-choice experiment (lab or online), simulate participants, export",
        description=(
            "Run the perceptual experiment on a stimulus set (Qt GUI), simulate participants "
            "through the same trial logic and response store, or export a store to CSV. "
            "See docs/experiment.md."
        ),
        parents=[common_options()],
    )
    sub = parser.add_subparsers(dest="experiment_command", metavar="ACTION", required=True)

    p_run = sub.add_parser(
        "run",
        help="run a session in the GUI",
        description="Open the experiment window for one participant session.",
        parents=[common_options()],
    )
    p_run.add_argument("stimuli", metavar="STIMULI", help="stimulus-set folder")
    p_run.add_argument(
        "--protocol",
        metavar="P",
        help="protocol TOML (must be the one the stimuli were built from; default: the copy "
        "in the manifest)",
    )
    p_run.add_argument(
        "--participant", metavar="ID", help="pseudonymous participant code (e.g. P07)"
    )
    p_run.add_argument(
        "--resume", action="store_true", help="continue the participant's interrupted session"
    )
    p_run.add_argument(
        "-o",
        "--store",
        metavar="FILE",
        default="responses.sqlite",
        help="response store (SQLite; created if absent; default: %(default)s)",
    )
    p_run.add_argument("--fullscreen", action="store_true", help="full screen (F11 toggles)")
    p_run.add_argument(
        "--fixation-ms", type=int, default=500, metavar="MS", help="fixation cross (%(default)s)"
    )
    p_run.add_argument(
        "--no-experimenter-screen",
        action="store_true",
        help="skip the set-up and level-check screen",
    )
    p_run.set_defaults(func=run)

    p_sim = sub.add_parser(
        "simulate",
        help="run simulated participants through the real trial logic and store",
        description=(
            "Simulated observers (psychometric accuracy per condition and SNR, viseme-class "
            "confusions, reaction times) answer every trial of the stimulus set."
        ),
        parents=[common_options()],
    )
    p_sim.add_argument("stimuli", metavar="STIMULI", help="stimulus-set folder")
    p_sim.add_argument("--participants", type=int, default=20, metavar="N", help="%(default)s")
    p_sim.add_argument(
        "-o", "--output", required=True, metavar="FILE", help="response store to write"
    )
    p_sim.add_argument("--protocol", metavar="P", help="protocol TOML (default: the manifest's)")
    p_sim.add_argument("--seed", type=int, default=0, help="simulation seed (%(default)s)")
    p_sim.add_argument("--prefix", default="sim-", help="participant id prefix (%(default)s)")
    p_sim.add_argument(
        "--append", action="store_true", help="add to an existing store instead of refusing"
    )
    p_sim.add_argument("--csv", metavar="FILE", help="also export the responses to CSV")
    p_sim.add_argument(
        "--observer",
        choices=("curves", "model"),
        default="curves",
        help="curves: psychometric curves fitted to the paper (default); model: answers drawn "
        "from the model observer's posterior of each clip (needs --posteriors)",
    )
    p_sim.add_argument(
        "--posteriors",
        metavar="PATH",
        help="'avhead observe' output folder or its posteriors.csv (for --observer model)",
    )
    p_sim.add_argument(
        "--curve",
        action="append",
        default=[],
        metavar="CONDITION=THRESHOLD,SPREAD",
        help="the observers' logistic psychometric curve of a condition: 50 %% point and spread "
        "in dB (repeatable; default: the fits to the paper's Table 1)",
    )
    p_sim.add_argument("--lapse", type=float, help="the observers' lapse rate (default 0.02)")
    p_sim.add_argument(
        "--threshold-sd",
        type=float,
        help="sd of the participants' threshold shifts in dB (default 1.5)",
    )
    p_sim.set_defaults(func=run)

    p_exp = sub.add_parser(
        "export",
        help="export a response store to CSV (one row per answered trial)",
        parents=[common_options()],
    )
    p_exp.add_argument("store", metavar="STORE", help="response store (SQLite)")
    p_exp.add_argument("-o", "--output", required=True, metavar="FILE", help="CSV file")
    p_exp.add_argument("--no-practice", action="store_true", help="main trials only")
    p_exp.add_argument(
        "--include-unanswered", action="store_true", help="also planned trials not answered"
    )
    p_exp.set_defaults(func=run)

    from perceptual.cli.experiment_web import add_parsers

    add_parsers(sub, common_options)
    return parser


def run(args: argparse.Namespace) -> int | None:
    from perceptual.cli.experiment_web import ACTIONS

    actions = {"run": _run, "simulate": _simulate, "export": _export, **ACTIONS}
    action = actions[args.experiment_command]
    return action(args)


def _open_store_for_participant(path, participant, resume):
    """Open the store and check the participant id before any window opens."""
    from pathlib import Path

    from perceptual.store import ResponseStore, validate_participant_id

    if participant is not None:
        validate_participant_id(participant)
    if resume and participant is None:
        from avhead.errors import ConfigError

        raise ConfigError("--resume needs --participant ID")
    path = Path(path)
    if resume and not path.exists():
        from perceptual.errors import StoreError

        raise StoreError(f"cannot resume: response store {path} does not exist")
    store = ResponseStore(path)
    try:
        if participant is not None:
            existing = store.find_session(participant)
            from perceptual.errors import StoreError

            if existing is None and resume:
                raise StoreError(
                    f"cannot resume: participant {participant} has no session in {path}"
                )
            if existing is not None and existing.status == "completed":
                raise StoreError(
                    f"participant {participant} has already completed the session in {path}; "
                    "choose another participant id"
                )
            if existing is not None and not resume:
                raise StoreError(
                    f"participant {participant} already has a session in {path} "
                    f"({store.n_answered(existing.session)} of {existing.n_trials} trials "
                    "answered); add --resume to continue it, or choose another participant id"
                )
    except BaseException:
        store.close()
        raise
    return store


def _run(args: argparse.Namespace) -> int:
    from perceptual.experiment import load_experiment
    from perceptual.gui.app import check_display

    exp = load_experiment(args.stimuli, args.protocol)
    check_display()
    store = _open_store_for_participant(args.store, args.participant, args.resume)
    try:
        from perceptual.gui import run_experiment
        from perceptual.gui.window import Timing

        protocol_arg = f" --protocol {args.protocol}" if args.protocol else ""
        hint = (
            f"avhead experiment run {args.stimuli}{protocol_arg} -o {args.store} "
            "--participant <code> --resume"
        )
        return run_experiment(
            protocol=exp.protocol,
            stimulus_set=exp.stimulus_set,
            store=store,
            participant=args.participant,
            resume=args.resume,
            fullscreen=args.fullscreen,
            timing=Timing(fixation_ms=args.fixation_ms),
            experimenter_screen=not args.no_experimenter_screen,
            resume_hint=hint,
        )
    finally:
        store.close()


def _simulate(args: argparse.Namespace) -> None:
    import logging
    import os
    from pathlib import Path

    from avhead._atomic import atomic_path
    from avhead.errors import ConfigError
    from perceptual.errors import StoreError
    from perceptual.experiment import load_experiment
    from perceptual.observer import simulate_experiment
    from perceptual.store import ResponseStore

    if args.participants < 1:
        raise ConfigError(f"--participants must be >= 1, got {args.participants}")
    posteriors = None
    if args.observer == "model":
        from perceptual.observer import load_posteriors

        if not args.posteriors:
            raise ConfigError("--observer model needs --posteriors (avhead observe's output)")
        posteriors = load_posteriors(args.posteriors)
    elif args.posteriors:
        raise ConfigError("--posteriors is only used with --observer model")
    model = _observer_model(args)
    exp = load_experiment(args.stimuli, args.protocol)
    out = Path(args.output)
    log = logging.getLogger("avhead.experiment")
    if out.exists() and not args.append:
        raise StoreError(f"{out} already exists; remove it or pass --append to add to it")
    if out.exists():
        with ResponseStore(out, create=False) as store:
            ids = simulate_experiment(
                store, protocol=exp.protocol, stimulus_set=exp.stimulus_set,
                n_participants=args.participants, seed=args.seed, prefix=args.prefix, model=model,
                posteriors=posteriors,
            )  # fmt: skip
    else:
        if not out.parent.is_dir():
            raise StoreError(f"cannot write {out}: folder {out.parent} does not exist")
        # Built under a temporary name and renamed when complete: no half-written store.
        with atomic_path(out, mode=0o600) as tmp:
            os.remove(tmp)
            with ResponseStore(tmp) as store:
                ids = simulate_experiment(
                    store, protocol=exp.protocol, stimulus_set=exp.stimulus_set,
                    n_participants=args.participants, seed=args.seed, prefix=args.prefix,
                    model=model,
                    posteriors=posteriors,
                )  # fmt: skip
    log.info("%d simulated participants written to %s", len(ids), out)
    if args.csv:
        with ResponseStore(out, create=False) as store:
            store.export_csv(args.csv)
    print(f"{len(ids)} simulated participants ({ids[0]} .. {ids[-1]}) -> {out}")


def _observer_model(args: argparse.Namespace):
    """The simulated observers' model from --curve / --lapse / --threshold-sd (None: default)."""
    from avhead.errors import ConfigError
    from perceptual.observer import ObserverModel, PsychometricCurve
    from perceptual.protocol import CONDITIONS

    if not args.curve and args.lapse is None and args.threshold_sd is None:
        return None
    default = ObserverModel()
    curves = dict(default.curves)
    for text in args.curve:
        cond, _, values = text.partition("=")
        parts = values.split(",")
        if cond not in CONDITIONS or len(parts) != 2:
            raise ConfigError(
                f"--curve expects CONDITION=THRESHOLD,SPREAD with a condition of "
                f"{', '.join(CONDITIONS)}, got {text!r}"
            )
        try:
            curves[cond] = PsychometricCurve(float(parts[0]), float(parts[1]))
        except ValueError as exc:
            raise ConfigError(f"--curve {text!r}: {exc}") from None
    return ObserverModel(
        curves=curves,
        lapse=default.lapse if args.lapse is None else args.lapse,
        threshold_sd_db=default.threshold_sd_db if args.threshold_sd is None else args.threshold_sd,
    )


def _export(args: argparse.Namespace) -> None:
    from perceptual.store import ResponseStore

    with ResponseStore(args.store, create=False) as store:
        frame_path = store.export_csv(
            args.output,
            include_practice=not args.no_practice,
            include_unanswered=args.include_unanswered,
        )
    print(f"{frame_path}")
