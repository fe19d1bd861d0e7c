"""Everything an experiment run checks before a participant sits down.

:func:`load_experiment` opens the stimulus set, verifies it against its manifest (every clip and
the reference noise present with its recorded size and sha256, nothing unexpected in
``clips/``), and reads the protocol, which must be the one the set was built from. Any problem
raises one :class:`~avhead.errors.AvheadError` with a one-line message, so that
``avhead experiment run`` and ``simulate`` fail (exit 2) before any window opens or any
response is written.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from perceptual.errors import ProtocolError, StimulusError

__all__ = ["Experiment", "load_experiment"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Experiment:
    """A checked protocol and stimulus set that belong together.

    Parameters
    ----------
    protocol : Protocol
        The protocol.
    stimulus_set : StimulusSet
        The stimulus set built from it.
    """

    protocol: Any  # perceptual.protocol.Protocol
    stimulus_set: Any  # perceptual.stimulus_set.StimulusSet


def load_experiment(
    stimuli: str | Path, protocol: str | Path | None = None, *, verify: bool = True
) -> Experiment:
    """Open and check a stimulus set and its protocol.

    Parameters
    ----------
    stimuli : path
        The stimulus-set folder.
    protocol : path, optional
        The protocol TOML; it must be byte-identical to the one stored in the manifest
        (same sha256). Without it, the manifest's copy is used.
    verify : bool
        Also hash every file and look for unexpected files (a few hundred ms for a full set).

    Returns
    -------
    Experiment
        The protocol and the stimulus set.

    Raises
    ------
    StimulusError
        If the set cannot be opened, does not match its manifest, has a clip whose label is
        not a response of the protocol, or lacks the practice clips the protocol asks for.
    ProtocolError
        If ``protocol`` cannot be read or is not the protocol the set was built from.
    """
    from perceptual.protocol import load_protocol
    from perceptual.stimulus_set import load_stimulus_set

    stimulus_set = load_stimulus_set(stimuli)
    if verify:
        report = stimulus_set.verify(hashes=True)
        if not report.ok:
            raise StimulusError(_one_line(report))
    if protocol is not None:
        loaded = load_protocol(protocol)
        if loaded.sha256 != stimulus_set.protocol_sha256:
            raise ProtocolError(
                f"protocol {protocol} (sha256 {loaded.sha256[:12]}...) is not the protocol the "
                f"stimulus set {stimulus_set.root} was built from ('{stimulus_set.protocol_name}', "
                f"sha256 {stimulus_set.protocol_sha256[:12]}...); pass that protocol or rebuild "
                "the stimuli"
            )
    else:
        loaded = stimulus_set.protocol()
    labels = set(loaded.response.labels)
    for clip in stimulus_set.clips:
        if clip.label not in labels:
            raise StimulusError(
                f"{stimulus_set.root}: clip {clip.id} has label {clip.label!r}, which is not a "
                f"response of protocol '{loaded.name}'"
            )
    if loaded.practice_trials and not stimulus_set.practice:
        raise StimulusError(
            f"{stimulus_set.root}: protocol '{loaded.name}' asks for {loaded.practice_trials} "
            "practice trials but the set has no practice clips"
        )
    _log.info(
        "stimulus set %s: %d clips, protocol %s", stimulus_set.root, len(stimulus_set), loaded.name
    )
    return Experiment(protocol=loaded, stimulus_set=stimulus_set)


def _one_line(report: Any) -> str:
    parts = []
    for what, files in (
        ("missing", report.missing),
        ("altered", report.altered),
        ("unexpected", report.unexpected),
    ):
        if files:
            shown = ", ".join(files[:3]) + (f" and {len(files) - 3} more" if len(files) > 3 else "")
            parts.append(f"{len(files)} {what} ({shown})")
    if report.count_problem:
        parts.append(report.count_problem)
    return (
        f"stimulus set {report.root} does not match its manifest: {'; '.join(parts)} "
        "(run 'avhead stimuli verify' for the full report)"
    )
