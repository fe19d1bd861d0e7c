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
    "PROTOCOL_VERSION",
    "STIMULI_FORMAT",
    "STIMULI_VERSION",
    "STORE_FORMAT",
    "STORE_VERSION",
]

#: The test's presentation conditions (section 6.2 of the paper), in report order.
CONDITIONS = ("audio_only", "natural", "synthetic_audio", "synthetic_true")
#: Who answered a session: a person, or a simulated participant.
KINDS = ("human", "simulated")

#: Experiment protocol (TOML) schema version.
PROTOCOL_VERSION = 1
#: Stimulus-set manifest (``manifest.json``).
STIMULI_FORMAT = "avhead-stimuli"
STIMULI_VERSION = 1
#: Response store (SQLite ``meta`` table).
STORE_FORMAT = "avhead-responses"
STORE_VERSION = 1
