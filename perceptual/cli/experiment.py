"""``avhead experiment run|simulate|export|devices|synctest|sync-analyse|web|serve|import``.

Run a session, simulate participants, export CSV; list the audio outputs; present
flash-and-click clips for a photodiode + microphone check and analyse that recording; and the
test online (``perceptual.cli.experiment_web``).
"""

from __future__ import annotations

import argparse

from avhead.validation import check_int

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
    _audio_options(p_run)
    p_run.add_argument(
        "--allow-silent",
        action="store_true",
        help="run even when there is no audio output device (the session is marked silent)",
    )
    p_run.set_defaults(func=run)

    p_dev = sub.add_parser(
        "devices",
        help="list the audio output devices Qt finds (name, rate, channels, latency)",
        parents=[common_options()],
    )
    p_dev.set_defaults(func=run)

    p_sync = sub.add_parser(
        "synctest",
        help="present flash-and-click clips through the trials' player (photodiode + mic check)",
        description=(
            "Play sync-test clips (a white frame and a click at the same instant) through the "
            "same player as the trials. Record a photodiode on the screen and a microphone at "
            "the listener's ear on two channels, then run 'avhead experiment sync-analyse'."
        ),
        parents=[common_options()],
    )
    p_sync.add_argument("--clips", type=int, default=20, metavar="N", help="%(default)s clips")
    p_sync.add_argument("--fps", type=int, default=25, help="clip frame rate (%(default)s)")
    p_sync.add_argument(
        "--gap-ms", type=int, default=700, metavar="MS", help="dark pause between clips"
    )
    p_sync.add_argument("--fullscreen", action="store_true", help="full screen")
    p_sync.add_argument(
        "-o", "--output", metavar="JSON", help="write the per-clip timing (and monitor offsets)"
    )
    _audio_options(p_sync)
    p_sync.set_defaults(func=run)

    p_ana = sub.add_parser(
        "sync-analyse",
        help="flash-to-click offsets in a two-channel recording (photodiode, microphone)",
        parents=[common_options()],
    )
    p_ana.add_argument("recording", metavar="REC.wav", help="two-channel recording")
    p_ana.add_argument(
        "--photodiode", type=int, default=0, metavar="CH", help="photodiode channel (0)"
    )
    p_ana.add_argument(
        "--microphone", type=int, default=1, metavar="CH", help="microphone channel (1)"
    )
    p_ana.add_argument("--store", metavar="FILE", help="response store to record the check in")
    p_ana.add_argument(
        "--participant", metavar="ID", help="the session (participant code) the check belongs to"
    )
    p_ana.set_defaults(func=run)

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


def _audio_options(parser) -> None:
    parser.add_argument(
        "--audio-device",
        metavar="NAME",
        help="audio output (a name, id or unique part of a name; see 'experiment devices'; "
        "default: the system's default output)",
    )
    parser.add_argument(
        "--record-monitor",
        nargs="?",
        const="@DEFAULT_MONITOR@",
        metavar="SOURCE",
        help="record the output's PulseAudio monitor (parec) and measure every clip's onset "
        "and audio-video offset from it (default source: %(const)s)",
    )


def run(args: argparse.Namespace) -> int | None:
    from perceptual.cli.experiment_web import ACTIONS

    actions = {
        "run": _run,
        "simulate": _simulate,
        "export": _export,
        "devices": _devices,
        "synctest": _synctest,
        "sync-analyse": _sync_analyse,
        **ACTIONS,
    }
    action = actions[args.experiment_command]
    return action(args)


def _prepare_gui():
    """Check the display and Qt's platform plugin, then create the QApplication."""
    from perceptual.gui.app import check_display
    from perceptual.qt_platform import check_platform_plugin

    check_display()
    check_platform_plugin()
    from perceptual.gui.app import ensure_application

    return ensure_application()


def _monitor_meter(source):
    if not source:
        return None, None
    from perceptual.presentation import MonitorSyncMeter
    from perceptual.pulse import MonitorRecorder

    recorder = MonitorRecorder(source).start()
    return recorder, MonitorSyncMeter(recorder)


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
    import shlex
    from pathlib import Path

    from perceptual.audio_devices import choose_output
    from perceptual.experiment import load_experiment

    exp = load_experiment(args.stimuli, args.protocol)
    _prepare_gui()
    existed = Path(args.store).exists()
    store = _open_store_for_participant(args.store, args.participant, args.resume)
    try:
        device = choose_output(args.audio_device, allow_silent=args.allow_silent)
    except BaseException:
        store.close()
        if not existed:  # refused before anything was stored: leave no empty store behind
            for suffix in ("", "-wal", "-shm"):
                Path(str(args.store) + suffix).unlink(missing_ok=True)
        raise
    recorder = None
    try:
        from perceptual.gui import run_experiment
        from perceptual.gui.window import Timing

        recorder, meter = _monitor_meter(args.record_monitor if device is not None else None)
        extra = [f"--protocol {shlex.quote(args.protocol)}"] if args.protocol else []
        if args.audio_device:
            extra.append(f"--audio-device {shlex.quote(args.audio_device)}")
        if device is None:
            extra.append("--allow-silent")
        hint = (
            f"avhead experiment run {shlex.quote(args.stimuli)} {' '.join(extra)} "
            f"-o {shlex.quote(args.store)} --participant {{participant}} --resume"
        ).replace("  ", " ")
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
            audio_device=device,
            silent=device is None,
            meter=meter,
        )
    finally:
        if recorder is not None:
            recorder.stop()
        store.close()


def _devices(args: argparse.Namespace) -> None:
    from perceptual.audio_devices import format_devices, list_outputs

    print(format_devices(list_outputs(measure_latency=True)))


def _synctest(args: argparse.Namespace) -> int:
    import json
    import logging
    import tempfile
    import time
    from pathlib import Path

    from avhead._atomic import atomic_write_text
    from avhead.errors import ConfigError
    from perceptual.audio_devices import choose_output
    from perceptual.synctest import write_sync_clip

    if args.clips < 1:
        raise ConfigError(f"--clips must be >= 1, got {args.clips}")
    if not 10 <= args.fps <= 120:
        raise ConfigError(f"--fps must be between 10 and 120, got {args.fps}")
    app = _prepare_gui()
    device = choose_output(args.audio_device)
    log = logging.getLogger("avhead.experiment")
    with tempfile.TemporaryDirectory(prefix="avhead-synctest-") as tmp:
        clips = []
        # Three flash positions (0.2, 0.24, 0.28 s at 25 fps) so that a fixed delay in the
        # recording chain cannot pass for synchrony by coincidence with the clip start.
        for k in range(min(args.clips, 3)):
            path = Path(tmp) / f"sync{k}.mp4"
            write_sync_clip(path, fps=args.fps, flash_s=0.2 + k / args.fps)
            clips.append(path)
        order = [clips[i % len(clips)] for i in range(args.clips)]
        recorder, meter = _monitor_meter(args.record_monitor)
        try:
            from perceptual.gui.synctest_window import SyncTestWindow

            window = SyncTestWindow(order, audio_device=device, meter=meter, gap_ms=args.gap_ms)
            window.resize(1280, 720)
            window.showFullScreen() if args.fullscreen else window.show()
            log.info("playing %d flash-and-click clips through %s", len(order), device.summary())
            window.start()
            while not window.done and window.error is None:
                app.processEvents()
                time.sleep(0.001)
        finally:
            if recorder is not None:
                recorder.stop()
    reports = window.reports
    rows = [
        {
            "clip": Path(r.path).name,
            "clip_onset_ms": r.onset_ms,
            "av_offset_ms": r.av_offset_ms,
            "measured_by": r.measured_by,
            "load_wait_ms": r.load_wait_ms,
        }
        for r in reports
    ]
    result = {
        "device": device.to_dict(),
        "clips": rows,
        "monitor": meter.summary() if meter is not None else None,
        "monitor_log": meter.log if meter is not None else [],
        "complete": window.error is None,
    }
    if args.output:
        text = json.dumps(result, indent=1, default=float)
        atomic_write_text(Path(args.output), text + "\n")
    measured = [r for r in reports if r.av_offset_ms is not None]
    print(f"{len(reports)} of {len(order)} sync-test clips played through {device.summary()}")
    if measured:
        import numpy as np

        av = np.array([r.av_offset_ms for r in measured])
        onset = np.array([r.onset_ms for r in measured if r.onset_ms is not None])
        how = "monitor" if meter is not None else "Qt clock"
        print(
            f"audio-video offset ({how}; picture − sound): median {np.median(av):.1f} ms, "
            f"max |offset| {np.abs(av).max():.1f} ms; clip onset median {np.median(onset):.1f}"
            f" ms, max {onset.max():.1f} ms"
        )
    if window.error is not None:
        raise ConfigError(f"synctest stopped: {window.error}")
    return 0


def _sync_analyse(args: argparse.Namespace) -> None:
    from perceptual.synctest import analyse_recording, read_recording

    if (args.store is None) != (args.participant is None):
        from avhead.errors import ConfigError

        raise ConfigError("--store and --participant go together (the session to store it in)")
    data, rate = read_recording(args.recording)
    result = analyse_recording(
        data,
        rate,
        photodiode=args.photodiode,
        microphone=args.microphone,
        source=args.recording,
    )
    print(f"{'#':>3} {'flash s':>9} {'offset ms':>10}")
    for i, (flash, off) in enumerate(zip(result.flashes_s, result.offsets_ms, strict=False)):
        print(f"{i + 1:>3} {flash:>9.3f} {off:>10.1f}")
    print(
        f"{len(result.offsets_ms)} flashes matched ({result.unmatched} without a click); "
        f"offset (picture − sound; positive = sound first): median {result.median_ms:.1f} ms, "
        f"sd {result.spread_ms:.1f} ms, range {min(result.offsets_ms):.1f} to "
        f"{max(result.offsets_ms):.1f} ms"
        if result.offsets_ms
        else f"no flash had a click within 200 ms ({result.unmatched} flashes)"
    )
    if args.store:
        from pathlib import Path

        from perceptual.errors import StoreError
        from perceptual.store import ResponseStore

        with ResponseStore(args.store, create=False) as store:
            session = store.find_session(args.participant)
            if session is None:
                raise StoreError(f"participant {args.participant} has no session in {args.store}")
            store.set_presentation(
                session.session,
                "sync_check",
                {**result.summary(), "recording": Path(args.recording).name, "rate": rate},
            )
        print(f"stored in {args.store} (session of {args.participant})")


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

    check_int("--participants", args.participants, minimum=1)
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
