"""The vocabulary a study shares across packages: conditions, session kinds, file formats.

perceptual writes stimulus sets and response stores; analysis reads them. Both take these names
from here (perceptual is the lower floor: analysis imports it, never the reverse), and the
response labels with their phonetic features and viseme classes from :mod:`perceptual.phonetics`
(``perceptual/data/phonetics.toml``).
"""

from __future__ import annotations

__all__ = [
    "CONDITIONS",
    "KINDS",
    "MODES",
    "PROTOCOL_VERSION",
    "STIMULI_FORMAT",
    "STIMULI_VERSION",
    "STORE_FORMAT",
    "STORE_VERSION",
    "STORE_READABLE_VERSIONS",
]

#: The test's presentation conditions (section 6.2 of the paper), in report order.
CONDITIONS = ("audio_only", "natural", "synthetic_audio", "synthetic_true")
#: Who answered a session: a person, or a simulated participant.
KINDS = ("human", "simulated")
#: Where a session ran: the lab's Qt app (and simulations), or a browser (docs/online.md).
MODES = ("lab", "online")

#: Experiment protocol (TOML) schema version.
PROTOCOL_VERSION = 1
#: Stimulus-set manifest (``manifest.json``).
STIMULI_FORMAT = "avhead-stimuli"
STIMULI_VERSION = 1
#: Response store (SQLite ``meta`` table).
STORE_FORMAT = "avhead-responses"
STORE_VERSION = 2
#: Versions that are read (1: no ``sessions.mode``, no ``screening`` table; upgraded in place by
#: the writer, read as all-lab sessions by analysis).
STORE_READABLE_VERSIONS = (1, 2)
