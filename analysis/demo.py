"""The whole study, end to end: ``avhead demo`` (and ``make demo``).

Stages, each a command a lab would run by hand (the demo runs exactly those commands,
in-process, through :func:`avhead.cli.main`):

1. check the reference data;
2. build the GRID s1 corpus (face tracking of every clip);
3. train the AV-HMM (N=28, M=5, t_c=3, full covariances);
4. evaluate AMSE / ACC on the held-out split;
5. animate both reference heads from a held-out sentence;
6. build the grid-letters stimulus set (4 conditions x 3 SNRs);
7. run simulated participants through the real trial logic and response store;
8. write the model report and the Table-1 report;
9. score the stimulus set with the model observer (``avhead observe``: an objective Table 1
   from the clips themselves), let simulated participants answer from its posteriors
   (``experiment simulate --observer model``) and report them, marked MODEL OBSERVER.
   A reduced run (``--small``) has too few natural training tokens and skips this stage.

Every stage records a fingerprint of its inputs in ``OUT/demo-stages.json``; a stage whose
fingerprint and outputs are unchanged is skipped, so a second run takes a fraction of the first.
The corpus and stimulus builds are resumable by themselves, so an interrupted demo continues
where it stopped.

The demo lives in :mod:`analysis` because it is the one package allowed to use all the others.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from avhead._atomic import atomic_write_text
from avhead.errors import AvheadError, ConfigError, DataError
from avhead.validation import sha256_file
from perceptual.templates import templates_dir

__all__ = ["DemoConfig", "SMALL", "run_demo", "REPO_PROTOCOLS"]

_log = logging.getLogger(__name__)

#: The packaged protocol templates (the same folder as a checkout's ``protocols/``).
REPO_PROTOCOLS = templates_dir()

STATE_FILE = "demo-stages.json"
HEADS = ("lee-perry-smith", "ict-facekit")


@dataclass(frozen=True)
class DemoConfig:
    """What the demo builds. The defaults are the paper's configuration on all of GRID s1.

    Parameters
    ----------
    output : pathlib.Path
        The demo folder (corpus, model, stimuli, responses, reports).
    states, mixtures, context : int, optional
        AV-HMM states N, Gaussians per state M and audio context t_c (default 28, 5, 3).
    participants : int, optional
        Simulated participants (default 20).
    jobs : int, optional
        Worker processes of the builds (default: the cores, at most 4).
    protocol : pathlib.Path, optional
        The experiment protocol (default the packaged ``grid-letters.toml``).
    test_list : pathlib.Path or None, optional
        Held-out utterance list of the corpus (default the packaged one).
    clips : tuple of str or None, optional
        Reduced runs: only these GRID clips (train and test); None keeps everything.
    labels : tuple of str or None, optional
        Reduced runs: restrict the protocol to these response labels.
    snrs_db : tuple of float or None, optional
        Reduced runs: restrict the protocol to these SNRs.
    heads : tuple of str, optional
        Reference heads animated (default both).
    animation_size : str, optional
        Frame size of the animations, ``"WxH"`` (default ``"640x480"``).
    iterations : int or None, optional
        Most EM iterations; None: the training default.
    extra : dict, optional
        Further options (``test``: held-out clips of a reduced run, ``quiet``).
    """

    output: Path
    states: int = 28
    mixtures: int = 5
    context: int = 3
    participants: int = 20
    jobs: int = max(1, min(os.cpu_count() or 1, 4))
    protocol: Path = REPO_PROTOCOLS / "grid-letters.toml"
    test_list: Path | None = REPO_PROTOCOLS / "grid-letters-test.txt"
    #: Reduced runs: only these GRID clips (train and test), and a protocol restricted to
    #: ``labels`` and ``snrs_db``; ``None`` keeps everything.
    clips: tuple[str, ...] | None = None
    labels: tuple[str, ...] | None = None
    snrs_db: tuple[float, ...] | None = None
    heads: tuple[str, ...] = HEADS
    animation_size: str = "640x480"
    iterations: int | None = None
    extra: dict = field(default_factory=dict)


#: The reduced demo of the test suite: a few clips, a small model, 2 participants.
SMALL = {
    # 8 training sentences and 3 held-out ones whose letter words (b, f, m) become the tokens
    "clips": (
        "bbaf2n",
        "bbal6n",
        "bbas1s",
        "bbaz4n",
        "bbbf6n",
        "bbbm1s",
        "bbbs4n",
        "bbbz8n",
        "lbij6n",
        "brif4n",
        "bram4p",
    ),
    "test": ("lbij6n", "brif4n", "bram4p"),
    "labels": ("j", "f", "m"),
    "snrs_db": (-10.0,),
    "states": 4,
    "mixtures": 1,
    "context": 1,
    "participants": 2,
    "iterations": 5,
    "animation_size": "160x120",
}


class _Stages:
    """Fingerprinted stages: run unless the same inputs already produced the outputs."""

    def __init__(self, output: Path, n_stages: int, echo: Callable[[str], None]):
        self.output = output
        self.path = output / STATE_FILE
        self.n_stages = n_stages
        self.index = 0
        self.echo = echo
        self.state: dict[str, str] = {}
        if self.path.is_file():
            try:
                self.state = json.loads(self.path.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError):
                self.state = {}

    def run(
        self,
        name: str,
        title: str,
        fingerprint: object,
        outputs: Sequence[Path],
        action: Callable[[], None],
    ) -> bool:
        self.index += 1
        key = hashlib.sha256(
            json.dumps(fingerprint, sort_keys=True, default=str).encode()
        ).hexdigest()
        header = f"[{self.index}/{self.n_stages}] {title}"
        if self.state.get(name) == key and all(p.exists() for p in outputs):
            self.echo(f"{header}: up to date, skipped")
            return False
        self.echo(header)
        started = time.perf_counter()
        # Forget the stage while it runs: an interruption must not look like success.
        self.state.pop(name, None)
        self._save()
        action()
        self.state[name] = key
        self._save()
        self.echo(f"    done in {time.perf_counter() - started:.1f} s")
        return True

    def _save(self) -> None:
        atomic_write_text(self.path, json.dumps(self.state, indent=1, sort_keys=True) + "\n")


_QUIET = False


def _cli(argv: Sequence[str], *, ok: tuple[int, ...] = (0,)) -> int:
    from avhead.cli import main

    argv = [str(a) for a in argv]
    # Each nested call sets the global quiet flag anew, so it must be repeated every time.
    code = main((["-q"] if _QUIET else []) + argv)
    if code not in ok:
        raise AvheadError(f"demo stage 'avhead {' '.join(argv)}' failed with exit code {code}")
    return code


def _file_digest(path: Path) -> str:
    return sha256_file(path) if path.is_file() else "missing"


def _grid_subset(clips: Sequence[str], folder: Path) -> Path:
    """A GRID folder holding only ``clips`` (symbolic links into the reference data)."""
    from avhead.data import data_path

    source = data_path("grid/s1")
    for sub, suffix in (("video", ".mpg"), ("align", ".align")):
        (folder / "s1" / sub).mkdir(parents=True, exist_ok=True)
        for clip in clips:
            target = source / sub / f"{clip}{suffix}"
            if not target.is_file():
                raise DataError(f"GRID clip {clip!r} not found: expected {target}")
            link = folder / "s1" / sub / f"{clip}{suffix}"
            if not link.exists():
                link.symlink_to(target)
    return folder


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # JSON string escapes are valid TOML
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise ConfigError(f"cannot write {type(value).__name__} value {value!r} to TOML")


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def _is_table_array(value: object) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(i, dict) for i in value)


def _to_toml(data: dict, prefix: str = "") -> str:
    """TOML text of parsed TOML data (scalars, arrays, tables and arrays of tables)."""
    lines = [
        f"{_toml_key(k)} = {_toml_value(v)}"
        for k, v in data.items()
        if not isinstance(v, dict) and not _is_table_array(v)
    ]
    for key, value in data.items():
        name = f"{prefix}{_toml_key(key)}"
        if isinstance(value, dict):
            lines += ["", f"[{name}]", _to_toml(value, f"{name}.").rstrip("\n")]
        elif _is_table_array(value):
            for item in value:
                lines += ["", f"[[{name}]]", _to_toml(item, f"{name}.").rstrip("\n")]
    return "\n".join(lines) + "\n"


def _reduced_protocol(config: DemoConfig, grid_root: Path | None, out: Path, model: Path) -> Path:
    """The demo's protocol: the configured one, restricted for reduced runs."""
    if config.labels is None and config.snrs_db is None and grid_root is None:
        return config.protocol
    data = tomllib.loads(config.protocol.read_text(encoding="utf-8"))
    data["participants"] = config.participants
    if config.snrs_db is not None:
        data["snrs_db"] = [float(s) for s in config.snrs_db]
    if config.labels is not None:
        labels = [label for label in data["response"]["labels"] if label in config.labels]
        data["response"]["labels"] = labels
        display = data["response"].get("display")
        if display:
            data["response"]["display"] = {k: v for k, v in display.items() if k in labels}
        words = data["tokens"].get("words")
        if words:
            data["tokens"]["words"] = {k: v for k, v in words.items() if k in labels}
        data["tokens"]["max_per_label"] = 1
        data.setdefault("practice", {})["trials"] = 0
    if grid_root is not None:
        data["tokens"]["path"] = str(grid_root)
    data["model"] = {"path": str(model)}
    header = f"# Written by avhead demo from {config.protocol.name}, restricted for a short run.\n"
    atomic_write_text(out, header + _to_toml(data))
    return out


def run_demo(config: DemoConfig, *, echo: Callable[[str], None] = print) -> dict:
    """Run every stage (skipping the ones already done); returns where everything is.

    Parameters
    ----------
    config : DemoConfig
        What to build.
    echo : callable, optional
        Called with each progress line (default :func:`print`).

    Returns
    -------
    dict
        Output name (``"corpus"``, ``"model"``, ``"Table-1 report"``...) -> path (a list of
        paths for the talking-head videos).

    Raises
    ------
    ConfigError
        If the protocol file is missing.
    DataError
        If the reference data is absent and cannot be fetched.
    AvheadError
        If a stage fails.
    """
    out = Path(config.output).resolve()
    if out.exists() and not out.is_dir():
        raise ConfigError(f"demo output {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    if not config.protocol.is_file():
        raise ConfigError(
            f"demo protocol {config.protocol} not found (run the demo from a "
            f"source checkout of avhead, or pass --protocol)"
        )
    global _QUIET
    _QUIET = bool(config.extra.get("quiet"))
    run = _Run(config=config, out=out, stages=_Stages(out, 12, echo), echo=echo)
    for stage in STAGES:
        stage(run)
    where = {
        "corpus": run.corpus,
        "model": run.model,
        "talking heads": run.videos,
        "stimuli": run.stimuli,
        "responses": run.responses,
        "model report": run.reports["model"] / "report.html",
        "Table-1 report": run.reports["responses"] / "report.html",
    }
    if run.observer_ok:
        where["MODEL OBSERVER"] = run.reports["observer"] / "table1.md"
        where["MODEL OBSERVER participants"] = run.reports["observer responses"] / "report.html"
    _summary(where, run.reports, echo)
    return {k: [str(p) for p in v] if isinstance(v, list) else str(v) for k, v in where.items()}


@dataclass
class _Run:
    """One demo run: its configuration, its stages and where its outputs go."""

    config: DemoConfig
    out: Path
    stages: _Stages
    echo: Callable[[str], None]
    grid_root: Path | None = None
    protocol: Path | None = None
    videos: list[Path] = field(default_factory=list)

    @property
    def corpus(self) -> Path:
        return self.out / "corpus"

    @property
    def model(self) -> Path:
        return self.out / "model.avhmm"

    @property
    def stimuli(self) -> Path:
        return self.out / "stimuli"

    @property
    def responses(self) -> Path:
        return self.out / "responses.sqlite"

    @property
    def observer_responses(self) -> Path:
        return self.out / "responses-observer.sqlite"

    @property
    def reports(self) -> dict[str, Path]:
        return {
            "model": self.out / "report-model",
            "responses": self.out / "report",
            "observer": self.out / "observer",
            "observer responses": self.out / "report-observer-participants",
        }

    @property
    def observer_ok(self) -> bool:
        # A reduced demo has too few natural training tokens outside its stimulus set.
        return self.config.clips is None


def _stage_data(run: _Run) -> None:
    """1. Reference data: present (AVHEAD_DATA) or fetched; offline and absent, one error."""
    from avhead.data import DATA_ENV, data_dir

    def check_data() -> None:
        datasets = ["candide3", "grid-s1", *run.config.heads]
        if _cli(["data", "check", *datasets], ok=(0, 1)) != 0:
            run.echo(f"    reference data incomplete in {data_dir()}: fetching")
            try:
                _cli(["data", "fetch", *datasets])
            except AvheadError as exc:
                raise DataError(
                    f"the reference data is not in {data_dir()} and cannot be fetched ({exc}); "
                    f"set {DATA_ENV} to a folder laid out like shared/data"
                ) from exc

    run.stages.run("data", f"reference data in {data_dir()}", [str(data_dir())], [], check_data)


def _stage_corpus(run: _Run) -> None:
    """2. Corpus (tracking); a reduced run links a subset of the clips."""
    config = run.config
    run.grid_root = _grid_subset(config.clips, run.out / "grid-subset") if config.clips else None
    test_list = config.test_list
    if config.clips:
        test_list = run.out / "test-list.txt"
        held_out = [c for c in config.extra.get("test", ()) if c in config.clips]
        atomic_write_text(test_list, "\n".join(held_out) + "\n")
    corpus_args = ["corpus", "build", "grid", "--speaker", "s1", "-o", run.corpus]
    corpus_args += ["--jobs", config.jobs]
    if run.grid_root is not None:
        corpus_args += ["--grid-root", run.grid_root]
    if test_list is not None:
        corpus_args += ["--test-list", test_list]
    run.stages.run(
        "corpus",
        "build the GRID s1 corpus (face tracking of every clip)",
        ["s1", config.clips, _file_digest(test_list) if test_list else None],
        [run.corpus / "corpus.json"],
        lambda: _cli(corpus_args),
    )


def _stage_train(run: _Run) -> None:
    """3. Training."""
    config = run.config
    train_args = ["train", "--corpus", run.corpus, "--states", config.states]
    train_args += ["--mixtures", config.mixtures, "--context", config.context, "-o", run.model]
    if config.iterations:
        train_args += ["--iterations", config.iterations]
    run.stages.run(
        "train",
        f"train the AV-HMM (N={config.states}, M={config.mixtures}, "
        f"t_c={config.context}, full covariances)",
        [train_args, _file_digest(run.corpus / "corpus.json")],
        [run.model],
        lambda: _cli(train_args),
    )


def _stage_evaluate(run: _Run) -> None:
    """4. Evaluation (always printed: it is the headline)."""
    run.stages.index += 1
    run.echo(f"[{run.stages.index}/{run.stages.n_stages}] AMSE / ACC on the held-out split")
    _cli(["evaluate", "--model", run.model, "--corpus", run.corpus, "--split", "test"])


def _stage_animate(run: _Run) -> None:
    """5. Talking heads from a held-out sentence."""
    from avhead.corpus import Corpus

    config = run.config
    held_out = Corpus.open(run.corpus).split("test")[0]
    run.videos = [run.out / f"talk-{head}.mp4" for head in config.heads]

    def animate() -> None:
        for head, video in zip(config.heads, run.videos, strict=True):
            _cli(
                [
                    "animate",
                    held_out.audio_path,
                    "--model",
                    run.model,
                    "--head",
                    head,
                    "-o",
                    video,
                    "--size",
                    config.animation_size,
                ]
            )

    run.stages.run(
        "animate",
        f"animate {', '.join(config.heads)} from held-out {held_out.id}",
        [_file_digest(run.model), held_out.id, config.heads, config.animation_size],
        run.videos,
        animate,
    )


def _stage_stimuli(run: _Run) -> None:
    """6. Stimuli."""
    run.protocol = _reduced_protocol(
        run.config, run.grid_root, run.out / "protocol.toml", run.model
    )
    stimuli_args = ["stimuli", "build", run.protocol, "--model", run.model, "-o", run.stimuli]
    stimuli_args += ["--jobs", run.config.jobs]
    run.stages.run(
        "stimuli",
        f"build the stimulus set of {run.config.protocol.name}",
        [_file_digest(run.protocol), _file_digest(run.model)],
        [run.stimuli / "manifest.json"],
        lambda: _cli(stimuli_args),
    )


def _simulate(run: _Run, store: Path, *extra) -> None:
    if store.exists():
        store.unlink()
    _cli(
        [
            "experiment",
            "simulate",
            run.stimuli,
            "--protocol",
            run.protocol,
            "--participants",
            run.config.participants,
            *extra,
            "-o",
            store,
        ]
    )


def _report_responses(store: Path, manifest: Path, folder: Path, *extra) -> None:
    shutil.rmtree(folder, ignore_errors=True)
    _cli(
        [
            "report",
            "responses",
            store,
            "--manifest",
            manifest,
            "--kind",
            "simulated",
            *extra,
            "-o",
            folder,
        ]
    )


def _stage_simulate(run: _Run) -> None:
    """7. Simulated participants through the real trial logic and store."""
    run.stages.run(
        "simulate",
        f"run {run.config.participants} simulated participants",
        [_file_digest(run.stimuli / "manifest.json"), run.config.participants],
        [run.responses],
        lambda: _simulate(run, run.responses),
    )


def _stage_reports(run: _Run) -> None:
    """8-9. The model report and the Table-1 report."""
    reports = run.reports

    def report_model() -> None:
        shutil.rmtree(reports["model"], ignore_errors=True)
        _cli(
            [
                "report",
                "model",
                "--model",
                run.model,
                "--corpus",
                run.corpus,
                "-o",
                reports["model"],
            ]
        )

    run.stages.run(
        "report-model",
        "model report (AMSE/ACC, Fig. 5)",
        [_file_digest(run.model)],
        [reports["model"] / "report.html"],
        report_model,
    )
    run.stages.run(
        "report",
        "Table-1 report (C_A, C_N, C_S, C_V, Fig. 6)",
        [_file_digest(run.responses)],
        [reports["responses"] / "report.html"],
        lambda: _report_responses(
            run.responses, run.stimuli / "manifest.json", reports["responses"]
        ),
    )


def _stage_observer(run: _Run) -> None:
    """10-12. The model observer: objective scores from the clips, participants that look."""
    reports = run.reports
    if not run.observer_ok:
        run.stages.index += 3
        run.echo(
            f"[{run.stages.index}/{run.stages.n_stages}] model observer: not run in a reduced "
            "demo (too few natural training tokens outside the stimulus set)"
        )
        return

    def observe() -> None:
        shutil.rmtree(reports["observer"], ignore_errors=True)
        _cli(
            [
                "observe",
                run.stimuli,
                "-o",
                reports["observer"],
                "--cache",
                run.out / "observer-cache",
            ]
        )

    run.stages.run(
        "observe",
        "MODEL OBSERVER: objective Table 1 from the clips (avhead observe)",
        [_file_digest(run.stimuli / "manifest.json"), "observer-1"],
        [reports["observer"] / "summary.json"],
        observe,
    )
    run.stages.run(
        "simulate-observer",
        f"run {run.config.participants} simulated participants answering from the MODEL "
        "OBSERVER's posteriors",
        [_file_digest(reports["observer"] / "posteriors.csv"), run.config.participants],
        [run.observer_responses],
        lambda: _simulate(
            run,
            run.observer_responses,
            "--observer",
            "model",
            "--posteriors",
            reports["observer"],
        ),
    )
    run.stages.run(
        "report-observer",
        "MODEL OBSERVER Table-1 report of those participants",
        [_file_digest(run.observer_responses)],
        [reports["observer responses"] / "report.html"],
        lambda: _report_responses(
            run.observer_responses,
            run.stimuli / "manifest.json",
            reports["observer responses"],
            "--banner",
            "MODEL OBSERVER",
        ),
    )


#: The demo's stages, in order (each skips itself when its inputs have not changed).
STAGES = (
    _stage_data,
    _stage_corpus,
    _stage_train,
    _stage_evaluate,
    _stage_animate,
    _stage_stimuli,
    _stage_simulate,
    _stage_reports,
    _stage_observer,
)


def _summary(where: dict, reports: dict, echo: Callable[[str], None]) -> None:
    echo("")
    echo("avhead demo: everything is in place")
    for name, path in where.items():
        paths = path if isinstance(path, list) else [path]
        for p in paths:
            echo(f"  {name:15s} {p}")
    metrics = reports["model"] / "metrics.md"
    table1 = reports["responses"] / "table1.md"
    for title, path in (
        ("Model quality (held-out split)", metrics),
        ("Table 1 (simulated participants) - curve-based, independent of the clips", table1),
        (
            "Table 1 (MODEL OBSERVER participants: answers drawn from the model observer's "
            "posteriors of the clips)",
            reports["observer responses"] / "table1.md",
        ),
        ("MODEL OBSERVER (objective, from the clips)", reports["observer"] / "table1.md"),
    ):
        if path.is_file():
            echo("")
            echo(title)
            echo(path.read_text(encoding="utf-8").rstrip())


def config_from_args(output: Path, *, small: bool, **overrides) -> DemoConfig:
    """A :class:`DemoConfig` for the full demo, or the reduced one of the test suite."""
    values: dict = {}
    if small:
        values.update({k: v for k, v in SMALL.items() if k != "test"})
        values["extra"] = {"test": SMALL["test"]}
    values.update({k: v for k, v in overrides.items() if v is not None})
    extra = dict(values.pop("extra", {}))
    if overrides.get("quiet"):
        extra["quiet"] = True
    values.pop("quiet", None)
    return DemoConfig(output=Path(output), extra=extra, **values)


def describe(config: DemoConfig) -> str:
    return json.dumps({k: str(v) for k, v in asdict(config).items()}, indent=1)
