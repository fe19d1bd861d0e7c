"""Hyper-parameter sweeps of the AV-HMM, run on a Dask cluster, resumable.

Every combination (a :class:`SweepPoint`: N states, M mixtures, context t_c, covariance type)
is one Dask task that trains a :class:`~avhead.model.SpeechModel` on the corpus's ``train``
split (:func:`avhead.training.train_model`) and evaluates it on the ``test`` split with each
conversion method (:func:`analysis.model_eval.evaluate_model`). The output folder::

    SWEEP/
      sweep.json             what was asked: corpus (path + manifest hash), settings, points
      points/<key>.json      one finished combination (written atomically when it finishes)
      points/<key>.failed.json   a combination that failed (retried by the next run)
      results.csv            one row per combination (rewritten after each one finishes)
      heatmap.png            ACC and AMSE per method over the grid
      models/<key>.avhmm     the trained models (with ``save_models``)

Running the same sweep again (after ^C, a crash or a lost cluster) skips the combinations in
``points/`` and runs the others; extending the grid reuses the combinations already done.
Workers read the corpus (and write models) at the paths the client gives, so a remote
cluster needs a shared filesystem and the same avhead installation.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from analysis.errors import AnalysisError
from analysis.sweep_report import plot_heatmap, results_table
from avhead._atomic import atomic_path, atomic_write_text
from avhead.errors import AvheadError, ConfigError
from avhead.training import DEFAULT_COVARIANCE_FLOOR

__all__ = [
    "SWEEP_FORMAT",
    "SWEEP_VERSION",
    "SweepPoint",
    "SweepSettings",
    "SweepReport",
    "sweep_grid",
    "run_point",
    "run_sweep",
    "load_results",
    "results_table",
    "plot_heatmap",
    "local_cluster",
]

_log = logging.getLogger(__name__)
SWEEP_FORMAT = "avhead-sweep"
SWEEP_VERSION = 1
COVARIANCES = ("full", "diag")
_N_MFCC_DEFAULT = 11


@dataclass(frozen=True, order=True)
class SweepPoint:
    """One combination of hyper-parameters.

    Parameters
    ----------
    n_states : int
        HMM states N.
    n_mixtures : int
        Gaussians per state M.
    context : int
        Audio context frames on each side of the current one.
    covariance : str, optional
        Covariance type of the Gaussians (default ``"full"``).
    """

    n_states: int
    n_mixtures: int
    context: int
    covariance: str = "full"

    @property
    def key(self) -> str:
        """File-name-safe id, e.g. ``N28_M5_tc3_full``."""
        return f"N{self.n_states}_M{self.n_mixtures}_tc{self.context}_{self.covariance}"

    def cost(self, n_mfcc: int = _N_MFCC_DEFAULT, n_visual: int = 4) -> float:
        """Relative training cost (N·M·D² per frame and iteration), to schedule big ones first."""
        d = n_mfcc * (2 * self.context + 1) + n_visual
        return self.n_states * self.n_mixtures * (d * d if self.covariance == "full" else d)


def _positive_ints(name: str, values: Iterable[Any], *, minimum: int) -> list[int]:
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            raise ConfigError(f"{name} must be integers >= {minimum}, got {v!r}")
        out.append(int(v))
    if not out:
        raise ConfigError(f"{name}: give at least one value")
    return sorted(set(out))


def sweep_grid(
    states: Iterable[int],
    mixtures: Iterable[int],
    contexts: Iterable[int],
    covariances: Iterable[str] = ("full",),
) -> list[SweepPoint]:
    """Every combination of the given values (duplicates removed), sorted.

    Parameters
    ----------
    states : iterable of int
        Numbers of states (>= 1).
    mixtures : iterable of int
        Numbers of Gaussians per state (>= 1).
    contexts : iterable of int
        Context widths (>= 0).
    covariances : iterable of str, optional
        Covariance types (default ``("full",)``).

    Returns
    -------
    list of SweepPoint
        The grid, sorted.

    Raises
    ------
    ConfigError
        If a list is empty, a value is not an integer in range, or a covariance is unknown.
    """
    states = _positive_ints("states", states, minimum=1)
    mixtures = _positive_ints("mixtures", mixtures, minimum=1)
    contexts = _positive_ints("context", contexts, minimum=0)
    covariances = sorted(set(covariances))
    bad = [c for c in covariances if c not in COVARIANCES]
    if bad or not covariances:
        raise ConfigError(f"covariance must be among {COVARIANCES}, got {bad or covariances}")
    return sorted(
        SweepPoint(n, m, c, cov)
        for n in states
        for m in mixtures
        for c in contexts
        for cov in covariances
    )


@dataclass(frozen=True)
class SweepSettings:
    """What every combination shares: methods evaluated, EM settings, seeds, splits.

    Parameters
    ----------
    methods : tuple of str, optional
        Conversion methods evaluated on every model (default hmmi, mmse, viterbi).
    init : str, optional
        Initialisation of the HMM inversion (default ``"conditional"``).
    n_iter : int, optional
        Most EM iterations (default 30).
    tol : float, optional
        EM convergence tolerance (default 1e-4).
    covariance_floor : float, optional
        Floor of the covariances, as in :class:`~avhead.training.TrainingSettings`.
    random_state : int, optional
        Seed of training and conversion (default 0).
    train_split, test_split : str, optional
        Corpus splits trained and evaluated on (default ``"train"``, ``"test"``).

    Raises
    ------
    ConfigError
        If a method is unknown or repeated, or another setting is invalid.
    """

    methods: tuple[str, ...] = ("hmmi", "mmse", "viterbi")
    init: str = "conditional"
    n_iter: int = 30
    tol: float = 1e-4
    covariance_floor: float = DEFAULT_COVARIANCE_FLOOR
    random_state: int = 0
    train_split: str = "train"
    test_split: str = "test"

    def __post_init__(self) -> None:
        from avhead.model import METHODS

        object.__setattr__(self, "methods", tuple(self.methods))
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise ConfigError(f"methods must be among {METHODS}, got {bad or list(self.methods)}")
        if len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"methods has duplicates: {list(self.methods)}")
        # The settings objects check the rest (init, n_iter, floors, seed).
        self.training(SweepPoint(1, 1, 0, "full"))
        self.conversion(self.methods[0])

    def training(self, point: SweepPoint):
        """The :class:`~avhead.training.TrainingSettings` of one combination."""
        from avhead.training import TrainingSettings

        return TrainingSettings(
            n_states=point.n_states,
            n_mixtures=point.n_mixtures,
            covariance=point.covariance,
            n_iter=self.n_iter,
            tol=self.tol,
            covariance_floor=self.covariance_floor,
            random_state=self.random_state,
        )

    def conversion(self, method: str):
        """The :class:`~avhead.conversion.Conversion` that scores ``method``."""
        from avhead.conversion import Conversion

        return Conversion(method=method, init=self.init, random_state=self.random_state)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["methods"] = list(self.methods)
        return out


# -- one combination (runs on a worker) ----------------------------------------------------


def _held_out_log_likelihood(model, corpus, split: str) -> tuple[float, int]:
    """log P(O | λ) per frame of ``split`` under the model (standardised [audio; visual])."""
    import numpy as np

    from avhead.hmm import AVHMM
    from avhead.training import corpus_features, visual_columns

    columns = visual_columns(corpus, model.visual_names)
    feats = corpus_features(corpus, split=split, config=model.feature_config)
    audio = np.concatenate([f.audio for f in feats])
    visual = np.concatenate([f.visual[:, columns] for f in feats])
    X = np.hstack(
        [model.audio_standardization.apply(audio), model.visual_standardization.apply(visual)]
    )
    lengths = np.array([len(f.audio) for f in feats])
    total = AVHMM.from_params(model.hmm).score(X, lengths)
    return total / len(X), len(X)


def run_point(
    corpus_path: str,
    point: SweepPoint,
    settings: SweepSettings,
    model_path: str | None = None,
) -> dict[str, Any]:
    """Train and evaluate one combination; the record stored in ``points/<key>.json``.

    An :class:`~avhead.errors.AvheadError` (e.g. too few frames for N·M Gaussians) gives a
    record with ``status = "failed"`` and the message instead of raising.

    Parameters
    ----------
    corpus_path : str
        The corpus folder.
    point : SweepPoint
        The combination.
    settings : SweepSettings
        The shared settings.
    model_path : str or None, optional
        Save the trained model there; None: not saved.

    Returns
    -------
    dict
        Strict-JSON record: ``point, key, host, status``, training and held-out figures and
        ``methods`` (AMSE/ACC per method), or ``error``; ``seconds``.
    """
    import platform

    from analysis.model_eval import evaluate_model
    from avhead.corpus.format import Corpus
    from avhead.features import FeatureConfig
    from avhead.training import train_model

    tic = time.perf_counter()
    record: dict[str, Any] = {"point": asdict(point), "key": point.key}
    record["host"] = platform.node()
    try:
        corpus = Corpus.open(corpus_path)
        model = train_model(
            corpus,
            settings=settings.training(point),
            config=FeatureConfig(context=point.context),
            split=settings.train_split,
        )
        em = model.metadata.get("em", {})
        record["train"] = {
            "seconds": model.metadata.get("seconds"),
            "n_utterances": len(model.metadata.get("utterances", [])),
            "n_frames": model.metadata.get("n_frames"),
            "em_iterations": len(em.get("history", [])),
            "converged": em.get("converged"),
            "log_likelihood_per_frame": model.metadata.get("train_log_likelihood_per_frame"),
        }
        if model_path is not None:
            record["model"] = str(model.save(model_path))
        ll, n_frames = _held_out_log_likelihood(model, corpus, settings.test_split)
        record["test"] = {"log_likelihood_per_frame": ll, "n_frames": n_frames}
        record["methods"] = {}
        for method in settings.methods:
            t0 = time.perf_counter()
            ev = evaluate_model(
                model, corpus, split=settings.test_split, conversion=settings.conversion(method)
            )
            pooled = ev.pooled()
            record["methods"][method] = {
                "amse": ev.amse,
                "acc": ev.acc,
                "amse_pooled": float(pooled["amse"]),
                "acc_pooled": float(pooled["acc"]),
                "n_utterances": len(ev.utterance_ids),
                "seconds": time.perf_counter() - t0,
            }
        record["status"] = "ok"
    except AvheadError as exc:
        record["status"] = "failed"
        record["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    record["seconds"] = time.perf_counter() - tic
    return _finite(record)


def _finite(value: Any) -> Any:
    """NaN/inf become None so that every record is strict JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalar
        return _finite(value.item())
    return value


# -- the sweep (client side) ---------------------------------------------------------------


@dataclass(frozen=True)
class SweepReport:
    """What a :func:`run_sweep` call did.

    Parameters
    ----------
    output : pathlib.Path
        The sweep folder.
    n_points : int
        Combinations of the sweep.
    n_new : int
        Combinations run by this call.
    n_skipped : int
        Combinations already done.
    failed : dict of str to str
        Key -> error message of each combination that failed.
    elapsed_s : float
        Wall time of the call, in seconds.
    table : pathlib.Path
        The results table (``results.csv``).
    heatmap : pathlib.Path or None
        The heatmap, None when no combination succeeded.
    scheduler : str
        The Dask scheduler used.
    extra : dict, optional
        Further fields.
    """

    output: Path
    n_points: int
    n_new: int
    n_skipped: int
    failed: dict[str, str]
    elapsed_s: float
    table: Path
    heatmap: Path | None
    scheduler: str
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> str:
        text = (
            f"{self.output}: {self.n_points} combinations ({self.n_new} run now in "
            f"{self.elapsed_s:.1f} s on {self.scheduler}, {self.n_skipped} already done); "
            f"table {self.table}"
        )
        if self.heatmap is not None:
            text += f", heatmap {self.heatmap}"
        if self.failed:
            text += f"; {len(self.failed)} failed: {', '.join(sorted(self.failed))}"
        return text


def _manifest_sha256(corpus_root: Path) -> str:
    from avhead.corpus.format import MANIFEST_NAME

    return hashlib.sha256((corpus_root / MANIFEST_NAME).read_bytes()).hexdigest()


def _check_output(
    output: Path, corpus_root: Path, settings: SweepSettings, points: Sequence[SweepPoint]
) -> dict[str, Any]:
    """The sweep description to write; refuses a folder holding another sweep or other files."""
    spec_path = output / "sweep.json"
    spec = {
        "format": SWEEP_FORMAT,
        "version": SWEEP_VERSION,
        "corpus": str(corpus_root),
        "corpus_manifest_sha256": _manifest_sha256(corpus_root),
        "settings": settings.to_dict(),
        "points": [p.key for p in points],
    }
    if output.exists() and not output.is_dir():
        raise AnalysisError(f"sweep output {output} exists and is not a folder")
    if spec_path.is_file():
        try:
            old = json.loads(spec_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise AnalysisError(f"{spec_path}: not a readable sweep description ({exc})") from exc
        if old.get("format") != SWEEP_FORMAT or old.get("version") != SWEEP_VERSION:
            raise AnalysisError(
                f"{spec_path}: expected format {SWEEP_FORMAT!r} version {SWEEP_VERSION}, found "
                f"{old.get('format')!r} version {old.get('version')!r}"
            )
        for key in ("corpus", "corpus_manifest_sha256", "settings"):
            if old.get(key) != spec[key]:
                raise AnalysisError(
                    f"{output} holds a sweep with another {key.replace('_', ' ')} "
                    f"({old.get(key)!r}, now {spec[key]!r}): its results cannot be mixed with "
                    "this one; use a new output folder"
                )
        spec["points"] = sorted(set(old.get("points", [])) | set(spec["points"]))
    elif output.is_dir() and any(output.iterdir()):
        raise AnalysisError(
            f"sweep output {output} is not empty and holds no sweep.json: choose a new or "
            "empty folder"
        )
    return spec


def load_results(output: str | Path) -> list[dict[str, Any]]:
    """Every finished and failed combination recorded in ``output/points/``.

    Parameters
    ----------
    output : str or pathlib.Path
        The sweep folder.

    Returns
    -------
    list of dict
        The records (:func:`run_point`), by file name; empty when there is none.

    Raises
    ------
    AnalysisError
        If a record cannot be read.
    """
    folder = Path(output) / "points"
    records = []
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:
            records.append(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError) as exc:
            raise AnalysisError(f"{path}: not a readable sweep result ({exc})") from exc
    return records


def local_cluster(n_workers: int | None = None):
    """A :class:`distributed.LocalCluster` on 127.0.0.1: one single-threaded process per core.

    Parameters
    ----------
    n_workers : int or None, optional
        Worker processes; None: the default number of jobs (the cores).

    Returns
    -------
    distributed.LocalCluster
        The running cluster (close it when done).

    Raises
    ------
    ConfigError
        If ``n_workers`` is not a positive integer.
    """
    from distributed import LocalCluster

    from avhead.corpus.build import default_jobs

    n = default_jobs() if n_workers is None else n_workers
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"workers must be a positive integer, got {n!r}")
    return LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address="127.0.0.1:0",  # loopback only, any free port (None means :8787)
    )


def _connect(scheduler: str | None, n_workers: int | None, timeout: float):
    from distributed import Client

    if scheduler is None:
        cluster = local_cluster(n_workers)
        return Client(cluster), cluster
    try:
        return Client(scheduler, timeout=timeout), None
    except (OSError, TimeoutError, ValueError) as exc:
        raise AnalysisError(
            f"cannot connect to the Dask scheduler at {scheduler} within {timeout:g} s: {exc}"
        ) from exc


def run_sweep(
    corpus: str | Path,
    points: Sequence[SweepPoint],
    output: str | Path,
    *,
    settings: SweepSettings | None = None,
    scheduler: str | None = None,
    n_workers: int | None = None,
    save_models: bool = False,
    connect_timeout: float = 10.0,
    on_record: Callable[[dict[str, Any]], None] | None = None,
) -> SweepReport:
    """Train and evaluate every point on a Dask cluster; resumes an interrupted sweep.

    Parameters
    ----------
    corpus : path
        The corpus folder (must hold ``train`` and ``test`` splits).
    points : sequence of SweepPoint
        See :func:`sweep_grid`.
    output : path
        The sweep folder (see the module docstring).
    settings : SweepSettings, optional
        The shared settings (default :class:`SweepSettings`).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://HOST:PORT``); default: a
        :func:`local_cluster` of ``n_workers`` processes started for this sweep.
    n_workers : int, optional
        Processes of the local cluster (default: the cores); unused with ``scheduler``.
    save_models : bool
        Keep every trained model in ``output/models/``.
    connect_timeout : float, optional
        Seconds to wait for ``scheduler`` (default 10).
    on_record : callable, optional
        Called with each finished record (after it is stored).

    Returns
    -------
    SweepReport
        Counts, failures and the table and heatmap files.

    Raises
    ------
    ConfigError
        If there is no point, or ``n_workers`` is invalid.
    AnalysisError
        If ``output`` holds something else or a sweep with another corpus or settings, or the
        scheduler cannot be reached.
    CorpusError
        If the corpus cannot be opened or lacks a split.
    """
    from distributed import as_completed

    from avhead._progress import progress
    from avhead.corpus.format import Corpus

    tic = time.perf_counter()
    settings = settings if settings is not None else SweepSettings()
    if not points:
        raise ConfigError("the sweep has no combination to run")
    opened = Corpus.open(corpus)
    for split in (settings.train_split, settings.test_split):
        opened.split(split)  # raises CorpusError naming the missing split
    corpus_root = opened.root.resolve()
    output = Path(output).resolve()
    spec = _check_output(output, corpus_root, settings, points)
    done = {r["key"] for r in load_results(output) if r.get("status") == "ok"}
    todo = sorted((p for p in points if p.key not in done), key=lambda p: -p.cost())
    failed: dict[str, str] = {}
    table_path, heatmap_path = output / "results.csv", output / "heatmap.png"

    def write_table():
        table = results_table(load_results(output), settings.methods)
        with atomic_path(table_path) as tmp:
            table.to_csv(tmp, index=False)
        return table

    scheduler_name = scheduler or "a local cluster"
    if todo:
        client, cluster = _connect(scheduler, n_workers, connect_timeout)
    # written once the cluster is there: a failed connection leaves nothing behind
    atomic_write_text(output / "sweep.json", json.dumps(spec, indent=1) + "\n")
    if todo:
        try:
            n_cores = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())
            scheduler_name = f"{client.scheduler.address} ({n_cores} worker threads)"
            _log.info(
                "sweep: %d combinations to run, %d already done, on %s",
                len(todo),
                len(done),
                scheduler_name,
            )
            token = hashlib.sha256(str(output).encode()).hexdigest()[:8]
            futures = {}
            for point in todo:
                model_path = str(output / "models" / f"{point.key}.avhmm") if save_models else None
                future = client.submit(
                    run_point,
                    str(corpus_root),
                    point,
                    settings,
                    model_path,
                    key=f"avhead-sweep-{token}-{point.key}",
                    pure=False,
                )
                futures[future] = point
            bar = progress(total=len(todo), desc="sweep", unit="model")
            try:
                for future in as_completed(list(futures)):
                    point = futures[future]
                    error = future.exception()
                    if error is not None:
                        record = {
                            "point": asdict(point),
                            "key": point.key,
                            "status": "failed",
                            "error": f"{type(error).__name__}: {error}",
                        }
                        _log.warning("sweep %s failed on the cluster: %r", point.key, error)
                    else:
                        record = future.result()
                    _store_record(output, record)
                    if record["status"] != "ok":
                        failed[point.key] = record.get("error", "")
                    else:
                        _log.info(
                            "sweep %s: %s",
                            point.key,
                            ", ".join(
                                f"{m} ACC {v['acc']:.3f} AMSE {v['amse']:.3f}"
                                for m, v in record["methods"].items()
                                if v.get("acc") is not None and v.get("amse") is not None
                            ),
                        )
                    write_table()
                    if on_record is not None:
                        on_record(record)
                    bar.update(1)
            finally:
                bar.close()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    table = write_table()
    heatmap = None
    if not table.empty and (table["status"] == "ok").any():
        heatmap = plot_heatmap(
            table,
            heatmap_path,
            methods=settings.methods,
            title=f"AV-HMM sweep on {corpus_root.name} (test split, mean over utterances)",
        )
    return SweepReport(
        output=output,
        n_points=len(points),
        n_new=len(todo),
        n_skipped=len(points) - len(todo),
        failed=failed,
        elapsed_s=time.perf_counter() - tic,
        table=table_path,
        heatmap=heatmap,
        scheduler=scheduler_name,
    )


def _store_record(output: Path, record: dict[str, Any]) -> None:
    folder = output / "points"
    ok_path, failed_path = folder / f"{record['key']}.json", folder / f"{record['key']}.failed.json"
    if record.get("status") == "ok":
        atomic_write_text(ok_path, json.dumps(_finite(record), indent=1) + "\n")
        failed_path.unlink(missing_ok=True)
    else:
        atomic_write_text(failed_path, json.dumps(_finite(record), indent=1) + "\n")
