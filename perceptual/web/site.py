"""``avhead experiment web``: a stimulus set and its protocol as a self-contained jsPsych site.

The site (``docs/online.md``)::

    SITE/
      index.html            the experiment page (jsPsych 8 + the avhead plugins)
      site.json             what the page runs: protocol fields, response grid, clips, screening
      config.js             the same JSON as a script (for hosts that serve no .json, file://)
      js/jspsych/...        jsPsych and its plugins, copied from node_modules (npm ci)
      js/plan.js            the trial planner (perceptual.trials, same seed rule)
      js/avhead-experiment.js, css/avhead.css
      clips/<id>.mp4        the clips, under their opaque names
      calibration/noise.wav the reference noise at presentation level
      screening/*.wav       headphone check (Woods et al. 2017) and sound check words
      server/manifest.json  a byte copy of the set's manifest (labels, conditions: never served)

The page never learns a main clip's label, condition or token: ``site.json`` lists each clip's id,
file, role and SNR (enough to plan the order), and the label of practice clips only (for the
feedback). The server and the import read the rest from ``server/manifest.json``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

from avhead import __version__
from avhead.errors import ConfigError
from perceptual.errors import StimulusError
from perceptual.response_keys import assign_keys, common_affix

__all__ = [
    "SITE_FORMAT",
    "SITE_VERSION",
    "build_site",
    "stimulus_digest",
    "load_site",
    "jspsych_dir",
    "response_grid",
]

SITE_FORMAT = "avhead-site"
SITE_VERSION = 1
PACKAGE_DIR = Path(__file__).resolve().parent
ASSETS = PACKAGE_DIR / "assets"
#: npm package -> the browser bundle copied into the site (js/jspsych/<name>.js)
BUNDLES = {
    "jspsych": ("jspsych/dist/index.browser.min.js", "jspsych.js"),
    "@jspsych/plugin-html-button-response": (
        "@jspsych/plugin-html-button-response/dist/index.browser.min.js",
        "plugin-html-button-response.js",
    ),
    "@jspsych/plugin-html-keyboard-response": (
        "@jspsych/plugin-html-keyboard-response/dist/index.browser.min.js",
        "plugin-html-keyboard-response.js",
    ),
    "@jspsych/plugin-audio-button-response": (
        "@jspsych/plugin-audio-button-response/dist/index.browser.min.js",
        "plugin-audio-button-response.js",
    ),
    "@jspsych/plugin-preload": (
        "@jspsych/plugin-preload/dist/index.browser.min.js",
        "plugin-preload.js",
    ),
    "@jspsych/plugin-survey-html-form": (
        "@jspsych/plugin-survey-html-form/dist/index.browser.min.js",
        "plugin-survey-html-form.js",
    ),
}

_log = logging.getLogger(__name__)


def stimulus_digest(folder: str | Path) -> str:
    """The stimulus set's identity recorded with every session: sha256 of ``manifest.json``.

    The one place the site, the server and the import take the set's digest from, so that a
    sealed manifest digest can replace it without touching them.

    Parameters
    ----------
    folder : str or pathlib.Path
        Folder holding the set's ``manifest.json``.

    Returns
    -------
    str
        Hexadecimal sha256 digest.
    """
    from perceptual.session import manifest_sha256

    return manifest_sha256(folder)


# -- jsPsych from npm ---------------------------------------------------------------------------


def jspsych_dir(*, install: bool = True) -> Path:
    """The ``node_modules`` folder holding jsPsych, installed with ``npm ci`` when absent.

    ``perceptual/web/package.json`` and ``package-lock.json`` pin the versions. The packages go
    into ``perceptual/web/node_modules`` when that folder is writable (a checkout), else into
    ``$AVHEAD_NPM_CACHE`` (default ``~/.cache/avhead/npm-<lock hash>``).

    Parameters
    ----------
    install : bool
        Run ``npm ci`` when the pinned packages are not installed (default); if False, raise.

    Returns
    -------
    pathlib.Path
        The ``node_modules`` folder.

    Raises
    ------
    ConfigError
        When the lock file is missing, jsPsych is not installed and ``install`` is False, npm is
        missing or ``npm ci`` fails.
    """
    lock = PACKAGE_DIR / "package-lock.json"
    if not lock.is_file():
        raise ConfigError(f"{lock} is missing: the jsPsych versions cannot be pinned")
    wanted = json.loads((PACKAGE_DIR / "package.json").read_text("utf-8"))["dependencies"]
    candidates = [PACKAGE_DIR]
    digest = hashlib.sha256(lock.read_bytes()).hexdigest()[:12]
    cache = Path(
        os.environ.get("AVHEAD_NPM_CACHE") or Path.home() / ".cache" / "avhead" / f"npm-{digest}"
    )
    candidates.append(cache)
    for folder in candidates:
        if _installed(folder / "node_modules", wanted):
            return folder / "node_modules"
    if not install:
        raise ConfigError(
            f"jsPsych is not installed (run 'npm ci' in {PACKAGE_DIR}, or 'make web-deps')"
        )
    target = PACKAGE_DIR if os.access(PACKAGE_DIR, os.W_OK) else cache
    if target != PACKAGE_DIR:
        target.mkdir(parents=True, exist_ok=True)
        for name in ("package.json", "package-lock.json"):
            shutil.copyfile(PACKAGE_DIR / name, target / name)
    npm = shutil.which("npm")
    if npm is None:
        raise ConfigError(
            "npm is needed once to install jsPsych from the npm registry (Debian: apt-get "
            "install npm)"
        )
    _log.info("installing jsPsych with npm ci in %s", target)
    result = subprocess.run(
        [npm, "ci", "--no-audit", "--no-fund", "--loglevel=error"],
        cwd=target, capture_output=True, text=True, check=False,
    )  # fmt: skip
    if result.returncode != 0 or not _installed(target / "node_modules", wanted):
        tail = (result.stderr or result.stdout).strip().splitlines()[-1:] or ["no output"]
        raise ConfigError(f"'npm ci' in {target} failed (exit {result.returncode}): {tail[0]}")
    return target / "node_modules"


def _installed(node_modules: Path, wanted: dict[str, str]) -> bool:
    for name, version in wanted.items():
        meta = node_modules / name / "package.json"
        try:
            if json.loads(meta.read_text("utf-8")).get("version") != version:
                return False
        except (OSError, ValueError):
            return False
    return all((node_modules / rel).is_file() for rel, _ in BUNDLES.values())


# -- the response grid, as the Qt app lays it out ------------------------------------------------


def response_grid(response: Any) -> dict[str, Any]:
    """The response screen of the Qt app (``perceptual.gui.widgets.ResponseGrid``) as data.

    Parameters
    ----------
    response : ResponseSet
        The protocol's response labels (``labels``, ``rows``, ``columns``, ``grid()``,
        ``text()``).

    Returns
    -------
    dict
        ``is_grid``, ``rows`` and ``columns`` headings (``id``, ``text``, ``key``; empty for a
        flat list), ``cells`` (rows of ``label``, ``text``, ``key``, ``row``, ``column``),
        ``prompt``, ``hint`` and ``keys_text``.
    """
    rows, columns = tuple(response.rows), tuple(response.columns)
    is_grid = bool(rows and columns)
    layout = response.grid()
    if is_grid:
        row_keys, column_keys = assign_keys(rows), assign_keys(columns)
        label_keys: dict[str, str] = {}
        col_heads = []
        for c, col in enumerate(columns):
            texts = [response.text(row[c]) for row in layout if c < len(row)]
            col_heads.append({"id": col, "text": common_affix(texts, suffix=True) or col,
                              "key": column_keys.get(col, "")})  # fmt: skip
        row_heads = []
        for r, row in enumerate(rows):
            texts = [response.text(lab) for lab in layout[r]]
            row_heads.append({"id": row, "text": common_affix(texts, suffix=False) or row,
                              "key": row_keys.get(row, "")})  # fmt: skip
    else:
        label_keys = assign_keys(list(response.labels))
        col_heads, row_heads = [], []
    cells = []
    for r, row_labels in enumerate(layout):
        out = []
        for c, label in enumerate(row_labels):
            text = response.text(label)
            key = label_keys.get(label, "")
            if key and not text.lower().startswith(key):
                text = f"{text}  [{key.upper()}]"
            out.append(
                {
                    "label": label,
                    "text": text,
                    "key": key,
                    "row": rows[r] if is_grid else "",
                    "column": columns[c] if is_grid else "",
                }
            )
        cells.append(out)
    return {
        "is_grid": is_grid,
        "rows": row_heads,
        "columns": col_heads,
        "cells": cells,
        "prompt": "Which syllable did you perceive?" if is_grid else "What did you perceive?",
        "hint": (
            "Click your answer, or type its consonant key then its vowel key (Backspace to cancel)."
            if is_grid
            else "Click your answer, or press its key."
        ),
        "keys_text": (
            "Keys: the consonant's key, then the vowel's key (shown on the answer screen)."
            if is_grid
            else "Keys: each answer's key (shown on the answer screen)."
        ),
    }


# -- the site -----------------------------------------------------------------------------------


#: The trial orders js/plan.js reproduces (perceptual.trials.RANDOMISATIONS of fixed designs).
WEB_RANDOMISATIONS = ("full", "blocked_by_snr")


def check_supported(protocol: Any) -> None:
    """Refuse protocols the site cannot run the same way as the lab (adaptive SNR tracks)."""
    if getattr(protocol, "is_adaptive", False) or protocol.randomisation not in WEB_RANDOMISATIONS:
        raise ConfigError(
            f"protocol '{protocol.name}': randomisation {protocol.randomisation!r} cannot run "
            f"online (the site plans {' or '.join(WEB_RANDOMISATIONS)} orders; adaptive tracks "
            "choose each SNR from the answers and run in the lab app only)"
        )


def site_config(exp: Any, *, fixation_ms: int, digest: str) -> dict[str, Any]:
    protocol, stimulus_set = exp.protocol, exp.stimulus_set
    clips = []
    for clip in stimulus_set.clips:
        entry = {"id": clip.id, "file": clip.file, "role": clip.role,
                 "snr_db": None if clip.snr_db is None else float(clip.snr_db)}  # fmt: skip
        if clip.role == "practice":
            entry["label"] = clip.label
        clips.append(entry)
    return {
        "format": SITE_FORMAT,
        "version": SITE_VERSION,
        "avhead_version": __version__,
        "stimuli_sha256": digest,
        "protocol": {
            "name": protocol.name,
            "sha256": protocol.sha256,
            "seed": int(protocol.seed),
            "randomisation": protocol.randomisation,
            "repetitions": int(protocol.repetitions),
            "practice_trials": int(protocol.practice_trials),
            "practice_feedback": bool(protocol.practice_feedback),
            "break_every": int(protocol.break_every),
            "instructions": (protocol.instructions or "").strip(),
            "labels": list(protocol.response.labels),
            "display": {lab: protocol.response.text(lab) for lab in protocol.response.labels},
            "fields": [
                {
                    "name": f.name,
                    "label": f.label,
                    "kind": f.kind,
                    "choices": list(f.choices),
                    "required": bool(f.required),
                }
                for f in protocol.participant_fields
            ],
        },
        "grid": response_grid(protocol.response),
        "clips": clips,
        "timing": {"fixation_ms": int(fixation_ms), "blank_ms": 400},
    }


def build_site(
    stimuli: str | Path,
    output: str | Path,
    *,
    protocol: str | Path | None = None,
    fixation_ms: int = 500,
    force: bool = False,
) -> Path:
    """Write the site of a stimulus set into ``output`` (a new folder, built then renamed).

    Raises :class:`~avhead.errors.AvheadError` subclasses when the set does not verify, the
    protocol is not the set's, ``output`` exists (without ``force``) or jsPsych cannot be
    installed.

    Parameters
    ----------
    stimuli : str or pathlib.Path
        Stimulus set folder.
    output : str or pathlib.Path
        Site folder to write; its parent must exist.
    protocol : str or pathlib.Path, optional
        Protocol file (default: the set's own protocol).
    fixation_ms : int
        Fixation cross duration before each clip, in ms (0..5000, default 500).
    force : bool
        Replace an existing site at ``output``.

    Returns
    -------
    pathlib.Path
        ``output``.

    Raises
    ------
    ConfigError
        For a bad ``fixation_ms``, an existing ``output``, a missing parent folder, a protocol
        the site cannot run (adaptive SNR) or jsPsych that cannot be installed.
    StimulusError
        When the set has no reference noise or the sound check cannot be spoken.
    """
    from perceptual.experiment import load_experiment
    from perceptual.web.screening import write_headphone_check, write_sound_check

    if not 0 <= int(fixation_ms) <= 5000:
        raise ConfigError(f"--fixation-ms must be within 0..5000 ms, got {fixation_ms}")
    output = Path(output)
    if output.exists() and not force:
        raise ConfigError(f"{output} already exists; remove it or pass --force to replace it")
    if output.exists() and not (output / "site.json").is_file():
        raise ConfigError(f"{output} exists and is not an avhead site: not replacing it")
    if not output.parent.is_dir():
        raise ConfigError(f"cannot write {output}: folder {output.parent} does not exist")
    exp = load_experiment(stimuli, protocol)
    check_supported(exp.protocol)
    stimulus_set = exp.stimulus_set
    if stimulus_set.reference_noise is None:
        raise StimulusError(f"{stimulus_set.root}: no reference/noise.wav for the level check")
    modules = jspsych_dir()
    digest = stimulus_digest(stimulus_set.root)
    config = site_config(exp, fixation_ms=fixation_ms, digest=digest)

    tmp = Path(tempfile.mkdtemp(prefix=f".{output.name}.", dir=output.parent))
    try:
        for folder in ("js/jspsych", "css", "clips", "calibration", "server"):
            (tmp / folder).mkdir(parents=True, exist_ok=True)
        for rel, name in BUNDLES.values():
            shutil.copyfile(modules / rel, tmp / "js" / "jspsych" / name)
        shutil.copyfile(modules / "jspsych" / "css" / "jspsych.css", tmp / "css" / "jspsych.css")
        shutil.copyfile(ASSETS / "plan.js", tmp / "js" / "plan.js")
        shutil.copyfile(ASSETS / "avhead-experiment.js", tmp / "js" / "avhead-experiment.js")
        shutil.copyfile(ASSETS / "avhead.css", tmp / "css" / "avhead.css")
        shutil.copyfile(ASSETS / "index.html", tmp / "index.html")
        for clip in stimulus_set.clips:
            target = tmp / clip.file
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(clip.path, target)
        shutil.copyfile(stimulus_set.reference_noise.path, tmp / "calibration" / "noise.wav")
        shutil.copyfile(stimulus_set.root / "manifest.json", tmp / "server" / "manifest.json")
        seed = int(exp.protocol.seed)
        config["screening"] = {
            "calibration": "calibration/noise.wav",
            "headphone": write_headphone_check(tmp / "screening", seed=seed),
            "sound": write_sound_check(
                tmp / "screening",
                labels=exp.protocol.response.labels,
                display=config["protocol"]["display"],
                seed=seed,
            ),
        }
        text = json.dumps(config, indent=1, ensure_ascii=False)
        (tmp / "site.json").write_text(text + "\n", "utf-8")
        (tmp / "config.js").write_text(f"window.AVHEAD_SITE = {text};\n", "utf-8")
        for path in tmp.rglob("*"):
            os.chmod(path, 0o755 if path.is_dir() else 0o644)
        os.chmod(tmp, 0o755)
        if output.exists():
            old = output.with_name(f".{output.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(output, old)
            os.replace(tmp, output)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, output)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _log.info("site %s: %d clips, protocol %s", output, len(stimulus_set.clips), exp.protocol.name)
    return output


def load_site(folder: str | Path) -> tuple[dict[str, Any], Any]:
    """The configuration of a built site and its stimulus manifest (a StimulusSet-like view).

    Returns ``(config, manifest)`` where ``manifest`` is the parsed ``server/manifest.json``
    (clips by id, the protocol). Raises :class:`ConfigError` for a folder that is no site.

    Parameters
    ----------
    folder : str or pathlib.Path
        A site built by :func:`build_site`.

    Returns
    -------
    config : dict
        The parsed ``site.json``.
    manifest : dict
        The parsed ``server/manifest.json``.

    Raises
    ------
    ConfigError
        When ``site.json`` is missing, unreadable or of another format or version, or
        ``server/manifest.json`` is missing or not the one the site was built with.
    """
    folder = Path(folder)
    path = folder / "site.json"
    try:
        config = json.loads(path.read_text("utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{folder} is not an avhead site (no site.json)") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: not readable JSON ({exc})") from exc
    if config.get("format") != SITE_FORMAT or config.get("version") != SITE_VERSION:
        raise ConfigError(
            f"{path}: expected format {SITE_FORMAT!r} version {SITE_VERSION}, found "
            f"{config.get('format')!r} version {config.get('version')!r}"
        )
    manifest = folder / "server" / "manifest.json"
    if not manifest.is_file():
        raise ConfigError(f"{folder}: server/manifest.json is missing (rebuild the site)")
    digest = stimulus_digest(manifest.parent)
    if digest != config.get("stimuli_sha256"):
        raise ConfigError(
            f"{manifest}: sha256 {digest[:12]}... is not the digest the site was built with "
            f"({str(config.get('stimuli_sha256'))[:12]}...)"
        )
    return config, json.loads(manifest.read_text("utf-8"))
