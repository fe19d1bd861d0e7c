"""The stimulus-set manifest, as the responses report uses it (``docs/formats.md``).

The report reads ``manifest.json`` (given as the file or its stimulus-set folder) to name the
protocol, to check each response's ``stimulus_id`` against the clip it claims to be (condition,
SNR, label), to count missing trials and to summarise the measured SNRs. Only the JSON is read;
the clips need not be present.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.errors import AnalysisError
from analysis.responses import CONDITIONS, Responses
from avhead.validation import json_digest, read_versioned_json, sha256_file
from perceptual.vocabulary import STIMULI_FORMAT, STIMULI_VERSION

__all__ = ["Manifest", "load_manifest", "check_responses", "manifest_labels"]


@dataclass(frozen=True)
class Manifest:
    """What the report needs from a stimulus manifest.

    Parameters
    ----------
    path : pathlib.Path
        The manifest file.
    protocol_name, protocol_sha256 : str
        The protocol the stimuli were made with.
    protocol_text : str
        The TOML text of the protocol ('' when absent).
    clips : pandas.DataFrame
        One row per clip: ``id, role, condition, snr_db, label, token, measured_snr_db``
        (``token`` '' and ``measured_snr_db`` NaN when absent).
    model_sha256, head : str, optional
        Provenance fields ('' when absent).
    digest : str, optional
        sha256 of the manifest's canonical form (its seal, what a session records).
    digests : frozenset of str, optional
        The digests a session may have recorded for this manifest: ``digest`` and the file's
        own sha256 (what stores of older versions recorded).
    """

    path: Path
    protocol_name: str
    protocol_sha256: str
    protocol_text: str
    clips: pd.DataFrame
    model_sha256: str = ""
    head: str = ""
    digest: str = ""  # sha256 of its canonical form: the seal, what a session records
    digests: frozenset[str] = frozenset()  # that and the file's sha256 (stores of older avheads)

    @property
    def main_clips(self) -> pd.DataFrame:
        return self.clips[self.clips["role"] == "main"]


def load_manifest(path: str | os.PathLike[str]) -> Manifest:
    """Read a stimulus manifest (``STIMULI/manifest.json`` or the folder ``STIMULI``).

    Parameters
    ----------
    path : str or os.PathLike
        The manifest file, or the stimulus-set folder holding ``manifest.json``.

    Returns
    -------
    Manifest
        The manifest's protocol, provenance and clip table.

    Raises
    ------
    AnalysisError
        If the file is missing, not JSON, of another format or version, or has no clips,
        malformed or duplicated clips, unknown conditions or non-numeric SNRs.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "manifest.json"
    if not path.is_file():
        raise AnalysisError(f"manifest {path} does not exist")
    data = read_versioned_json(
        path, format=STIMULI_FORMAT, version=STIMULI_VERSION, what="manifest", error=AnalysisError
    )
    digest = json_digest(data, exclude=("seal",))
    seal = data.get("seal")
    if isinstance(seal, dict) and seal.get("sha256") != digest:
        raise AnalysisError(
            f"manifest {path} was altered after the stimuli were built: its seal is "
            f"{str(seal.get('sha256'))[:12]}..., its content hashes to {digest[:12]}..."
        )
    clips = data.get("clips")
    if not isinstance(clips, list) or not clips:
        raise AnalysisError(f"manifest {path}: 'clips' must be a non-empty list")
    rows = []
    for k, clip in enumerate(clips):
        if not isinstance(clip, dict):
            raise AnalysisError(f"manifest {path}: clips[{k}] is not an object")
        missing = [f for f in ("id", "role", "condition", "snr_db", "label") if f not in clip]
        if missing:
            raise AnalysisError(f"manifest {path}: clips[{k}] lacks {', '.join(missing)}")
        if clip["condition"] not in CONDITIONS:
            raise AnalysisError(
                f"manifest {path}: clips[{k}] has unknown condition {clip['condition']!r}"
            )
        try:
            snr = np.nan if clip["snr_db"] is None else float(clip["snr_db"])
            measured = clip.get("measured_snr_db")
            measured = np.nan if measured is None else float(measured)
        except (TypeError, ValueError):
            raise AnalysisError(f"manifest {path}: clips[{k}] has a non-numeric SNR") from None
        if np.isnan(snr) and clip["role"] == "main":
            raise AnalysisError(f"manifest {path}: main clip clips[{k}] has no snr_db")
        rows.append(
            {
                "id": str(clip["id"]),
                "role": str(clip["role"]),
                "condition": clip["condition"],
                "snr_db": snr,
                "label": str(clip["label"]),
                "token": str(clip.get("token", "")),
                "measured_snr_db": measured,
            }
        )
    table = pd.DataFrame(rows)
    duplicated = table["id"][table["id"].duplicated()]
    if len(duplicated):
        raise AnalysisError(f"manifest {path}: clip id {duplicated.iloc[0]!r} appears twice")
    protocol = data.get("protocol") or {}
    return Manifest(
        path=path,
        protocol_name=str(protocol.get("name", "")),
        protocol_sha256=str(protocol.get("sha256", "")),
        protocol_text=str(protocol.get("text", "")),
        clips=table,
        model_sha256=str(data.get("model_sha256", "")),
        head=str(data.get("head", "")),
        digest=digest,
        digests=frozenset((digest, sha256_file(path))),
    )


def check_responses(responses: Responses, manifest: Manifest) -> list[str]:
    """Check responses against the manifest; returns notes for the report.

    Parameters
    ----------
    responses : Responses
        Validated responses.
    manifest : Manifest
        The manifest of the stimulus set they were collected with.

    Returns
    -------
    list of str
        Notes: the stimulus-id check, participants with fewer trials than main clips, and the
        measured SNRs of the main clips.

    Raises
    ------
    AnalysisError
        when a response's ``stimulus_id`` is not in the manifest, or its condition, SNR or label
        differ from the clip's.
    """
    notes: list[str] = []
    trials = responses.trials
    _check_session_digests(responses, manifest)
    main = manifest.main_clips.set_index("id")
    if "stimulus_id" in trials.columns and (trials["stimulus_id"] != "").any():
        ids = trials["stimulus_id"]
        known = ids.isin(manifest.clips["id"])
        if (~known & (ids != "")).any():
            bad = ids[~known & (ids != "")]
            raise AnalysisError(
                f"{responses.source}: stimulus_id {bad.iloc[0]!r} (and {len(bad) - 1} more) not "
                f"in the manifest {manifest.path}; were the responses collected with this "
                "stimulus set?"
            )
        clips = manifest.clips.set_index("id").loc[ids[ids != ""]]
        sub = trials[ids != ""]
        for column, clip_column in (
            ("condition", "condition"),
            ("snr_db", "snr_db"),
            ("stimulus_label", "label"),
        ):
            mine = sub[column].astype(str if column != "snr_db" else float).to_numpy()
            theirs = clips[clip_column].astype(str if column != "snr_db" else float).to_numpy()
            differ = mine != theirs
            if differ.any():
                k = int(np.flatnonzero(differ)[0])
                raise AnalysisError(
                    f"{responses.source}: {int(differ.sum())} trial(s) disagree with the manifest "
                    f"{manifest.path} on {column}; first: stimulus_id "
                    f"{sub['stimulus_id'].iloc[k]!r} "
                    f"has {column} {mine[k]!r} in the responses, {theirs[k]!r} in the manifest"
                )
        notes.append(
            f"every stimulus_id matches a clip of {manifest.path.name} (condition, SNR, label)"
        )
    expected = len(main)
    per = trials.groupby("participant").size()
    short = per[per < expected]
    if len(short):
        listed = ", ".join(f"{p} ({n} of {expected})" for p, n in short.items())
        notes.append(f"participants with fewer trials than the {expected} main clips: {listed}")
    measured = main["measured_snr_db"]
    if measured.notna().any():
        summary = main.groupby("snr_db")["measured_snr_db"].agg(["mean", "min", "max"])
        parts = [
            f"{snr:g} dB: measured {row['mean']:.2f} ({row['min']:.2f} to {row['max']:.2f})"
            for snr, row in summary.sort_index(ascending=False).iterrows()
        ]
        notes.append("measured SNR of the main clips: " + "; ".join(parts))
    return notes


def _check_session_digests(responses: Responses, manifest: Manifest) -> None:
    """Refuse responses whose sessions ran with another stimulus manifest than ``manifest``."""
    trials = responses.trials
    if "stimuli_sha256" not in trials.columns:
        return
    recorded = {str(d).strip() for d in trials["stimuli_sha256"]} - {"", "nan", "None"}
    foreign = sorted(recorded - manifest.digests)
    if foreign:
        raise AnalysisError(
            f"{responses.source}: the sessions ran with the stimulus manifest sha256 "
            f"{foreign[0][:12]}..., the manifest {manifest.path} given is "
            f"{manifest.digest[:12]}...: these responses were not collected with this "
            "stimulus set (or it was altered since)"
        )


def manifest_labels(manifest: Manifest):
    """The response set the manifest implies, or None to let the responses decide.

    Read from the protocol's TOML text (``[response]`` with ``labels``, or ``consonants`` /
    ``rows`` and ``vowels`` / ``columns``); failing that, the labels of the clips when no
    packaged set holds them all.

    Parameters
    ----------
    manifest : Manifest
        A loaded manifest.

    Returns
    -------
    LabelSet or None
        The response set, or None when a packaged set holds every clip label.

    Raises
    ------
    AnalysisError
        If the protocol text is not TOML.
    """
    import tomllib

    from perceptual.phonetics import LabelSet, label_set_names, named_label_set

    if manifest.protocol_text:
        try:
            data = tomllib.loads(manifest.protocol_text)
        except tomllib.TOMLDecodeError as exc:
            raise AnalysisError(
                f"manifest {manifest.path}: the protocol text is not TOML ({exc})"
            ) from None
        response = data.get("response")
        if isinstance(response, dict):
            labels = response.get("labels")
            rows = response.get("consonants", response.get("rows"))
            cols = response.get("vowels", response.get("columns"))
            if isinstance(labels, list) and labels:
                return LabelSet.from_labels(labels, name=manifest.protocol_name)
            if isinstance(rows, list) and isinstance(cols, list) and rows and cols:
                return LabelSet.from_labels(
                    [f"{r}{c}" for r in rows for c in cols], name=manifest.protocol_name
                )
    clip_labels = list(dict.fromkeys(manifest.clips["label"]))
    for name in label_set_names():
        if set(clip_labels) <= set(named_label_set(name).labels):
            return None
    return LabelSet.from_labels(clip_labels, name=manifest.protocol_name)
