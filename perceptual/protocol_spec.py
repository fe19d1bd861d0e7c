"""The protocol's vocabulary and its frozen objects (schema version 1).

Constants (conditions, noise types, ...) and the dataclasses a parsed protocol is made of; the
rules that build them from TOML are in :mod:`perceptual._protocol_schema`, and
:func:`perceptual.protocol.load_protocol` is the entry point. Kept apart from the parser so that
the schema can import these without importing the parser back.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from perceptual.adaptive import AdaptiveSpec
from perceptual.vocabulary import CONDITIONS, PROTOCOL_VERSION

__all__ = [
    "PROTOCOL_VERSION",
    "CONDITIONS",
    "NEEDS_MODEL",
    "NEEDS_HEAD",
    "SNR_RANGE_DB",
    "RANDOMISATIONS",
    "FIELD_KINDS",
    "NOISE_TYPES",
    "SNR_REFERENCES",
    "LEVEL_REFERENCES",
    "AUDIO_ONLY_SHOWS",
    "TOKEN_SOURCES",
    "FOLDER_LABELLING",
    "TOKEN_TRIM",
    "TOKEN_CHOICE",
    "PROCEDURES",
    "ResponseSet",
    "FieldSpec",
    "NoiseSpec",
    "OutputSpec",
    "HeadSpec",
    "TokenSpec",
    "ModelSpec",
    "Protocol",
    "resolve_protocol_path",
]

NEEDS_MODEL = frozenset({"synthetic_audio"})
NEEDS_HEAD = frozenset({"synthetic_audio", "synthetic_true"})
SNR_RANGE_DB = (-40.0, 40.0)
RANDOMISATIONS = ("full", "blocked_by_snr")
FIELD_KINDS = ("text", "int", "choice")
NOISE_TYPES = ("speech_shaped", "white")
SNR_REFERENCES = ("active_level", "rms")
LEVEL_REFERENCES = ("noise", "speech", "mixture")
AUDIO_ONLY_SHOWS = ("still_head", "blank")
TOKEN_SOURCES = ("grid", "folder")
FOLDER_LABELLING = ("filename", "csv")
TOKEN_TRIM = ("none", "energy", "vad")
TOKEN_CHOICE = ("random", "first", "snr")
PROCEDURES = ("fixed", "adaptive")


# --------------------------------------------------------------------------------------------
# The protocol object
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ResponseSet:
    """The response alternatives: a consonant x vowel grid, or a plain list of labels.

    ``labels`` are ASCII ids (``"ba"``, ``"shi"``); for a grid they are ``row + column`` in
    row-major order. ``display`` maps every label to the text shown on its button.

    Parameters
    ----------
    labels : tuple of str
        The response labels, in order.
    rows : tuple of str, optional
        Grid rows (consonants); empty for a plain list.
    columns : tuple of str, optional
        Grid columns (vowels); empty for a plain list.
    display : Mapping[str, str], optional
        Label -> button text; a label missing from it shows as itself.
    """

    labels: tuple[str, ...]
    rows: tuple[str, ...] = ()
    columns: tuple[str, ...] = ()
    display: Mapping[str, str] = field(default_factory=dict)

    def grid(self) -> list[list[str]]:
        """Labels laid out as rows x columns; a plain list is laid out near-square."""
        if self.rows and self.columns:
            return [[r + c for c in self.columns] for r in self.rows]
        n_cols = max(1, math.ceil(math.sqrt(len(self.labels))))
        return [list(self.labels[i : i + n_cols]) for i in range(0, len(self.labels), n_cols)]

    def text(self, label: str) -> str:
        """The button text of ``label``."""
        return self.display.get(label, label)


@dataclass(frozen=True)
class FieldSpec:
    """A field of the participant dialog.

    Parameters
    ----------
    name : str
        ASCII id of the field, unique in the protocol.
    label : str
        Text shown next to the field.
    kind : str
        ``"text"``, ``"int"`` or ``"choice"``.
    choices : tuple of str, optional
        The alternatives of a ``"choice"`` field (empty otherwise).
    required : bool, optional
        Whether the dialog refuses an empty answer (default True).
    """

    name: str
    label: str
    kind: str  # "text" | "int" | "choice"
    choices: tuple[str, ...] = ()
    required: bool = True


@dataclass(frozen=True)
class NoiseSpec:
    """How the masking noise is made and mixed (see :mod:`perceptual.noise`).

    Parameters
    ----------
    type : str, optional
        ``"speech_shaped"`` (default) or ``"white"``.
    snr_reference : str, optional
        Speech level the SNR refers to: ``"active_level"`` (ITU-T P.56 active speech level,
        default) or ``"rms"`` (RMS over the whole token).
    level_reference : str, optional
        What is held at ``level_dbfs`` across clips: ``"noise"`` (default), ``"speech"`` or
        ``"mixture"``.
    level_dbfs : float, optional
        That level, in dB re full scale RMS (default -20).
    lead_s, lag_s : float, optional
        Noise before and after the token, in seconds (default 0.5 each).
    ramp_s : float, optional
        Raised-cosine fade-in/out of the noise, in seconds (default 0.05).
    peak_limit_dbfs : float, optional
        No sample may exceed this, in dBFS (default -1).
    """

    type: str = "speech_shaped"
    snr_reference: str = "active_level"
    level_reference: str = "noise"
    level_dbfs: float = -20.0
    lead_s: float = 0.5
    lag_s: float = 0.5
    ramp_s: float = 0.05
    peak_limit_dbfs: float = -1.0


@dataclass(frozen=True)
class OutputSpec:
    """Size, rate and encoding of the clips.

    Parameters
    ----------
    width, height : int, optional
        Frame size in pixels, even (default 320 x 320).
    fps : float, optional
        Frame rate of the clips (default 25).
    sample_rate : int, optional
        Audio rate in Hz (default 44100).
    crf : int, optional
        H.264 quality, 0-51, lower is better (default 18).
    audio_bitrate : int, optional
        AAC bit rate in bit/s (default 128000).
    background : tuple of int, optional
        RGB colour of blank frames and letterboxing (default mid grey).
    face_margin : float, optional
        Natural condition: margin added around the detected face box, as a fraction of its
        size (default 0.35).
    """

    width: int = 320
    height: int = 320
    fps: float = 25.0
    sample_rate: int = 44100
    crf: int = 18
    audio_bitrate: int = 128000
    background: tuple[int, int, int] = (128, 128, 128)
    face_margin: float = 0.35


@dataclass(frozen=True)
class HeadSpec:
    """The head that the synthetic conditions (and a still audio-only screen) show.

    Parameters
    ----------
    name : str, optional
        Reference-head name or head file; empty when no head is given.
    calibration : str, optional
        Calibration/rig file for that head; empty: the automatic calibration.
    fill : float, optional
        Fraction of the image height the Candide-3 face spans (default 0.9).
    texture : str, optional
        Colour image for a head file whose texture is a separate file; empty: none.
    drive : str, optional
        ``"retarget"`` (the paper's rule), ``"blendshapes"`` (the head's own ARKit morph
        targets), or empty (the calibration's drive option, retarget by default).
    """

    name: str = ""
    calibration: str = ""
    fill: float = 0.9  # fraction of the image height the Candide-3 face spans
    texture: str = ""  # colour image for a head file whose texture is a separate file
    # "retarget" (the paper's rule), "blendshapes" (the head's own ARKit morph targets), or ""
    # (the calibration's drive option, retarget by default)
    drive: str = ""

    @property
    def given(self) -> bool:
        return bool(self.name)


@dataclass(frozen=True)
class TokenSpec:
    """Where the syllable tokens come from (see :mod:`perceptual.tokens`).

    Parameters
    ----------
    source : str
        ``"grid"`` or ``"folder"``.
    path : str
        The folder of recordings, or the GRID root (a protocol path string).
    speaker : str, optional
        GRID speaker (default ``"s1"``).
    words : Mapping[str, str], optional
        GRID: label -> word in the alignments (default: the labels themselves).
    margin_before_s, margin_after_s : float, optional
        GRID: seconds of audio/video kept around the aligned word (default 0.05).
    max_per_label : int, optional
        At most this many tokens per label (0, the default, keeps all).
    labelling : str, optional
        Folder: label from the file name (``"filename"``, default) or from a CSV (``"csv"``).
    csv : str, optional
        Folder: CSV with columns ``file,label`` (optional ``start_s,end_s``).
    pattern : str, optional
        Folder: regex whose named group ``label`` is applied to the file stem.
    extensions : tuple of str, optional
        Folder: file extensions taken as recordings.
    corpus : str, optional
        The AV-HMM's training corpus folder; empty: the one the model records.
    exclude_training : bool, optional
        Drop tokens from training utterances (default True); otherwise refuse to build.
    trim : {"none", "energy", "vad"}, optional
        Cut each token to its speech (:func:`perceptual.tokens.trim_tokens`); default none.
    trim_before_s, trim_after_s : float, optional
        With ``trim``: seconds kept before the speech onset and after its offset (0.1).
    trim_length_s : float, optional
        With ``trim``: every token this long (0: to the offset plus ``trim_after_s``).
    choose : {"random", "first", "snr"}, optional
        Which takes of a label ``max_per_label`` keeps (default a seeded random choice).
    """

    source: str
    path: str
    speaker: str = "s1"
    words: Mapping[str, str] = field(default_factory=dict)
    margin_before_s: float = 0.05
    margin_after_s: float = 0.05
    max_per_label: int = 0
    labelling: str = "filename"
    csv: str = ""
    pattern: str = r"^(?P<label>[A-Za-z]+)"
    extensions: tuple[str, ...] = (".mp4", ".mov", ".mkv", ".avi", ".mpg", ".webm")
    corpus: str = ""
    exclude_training: bool = True
    trim: str = "none"
    trim_before_s: float = 0.1
    trim_after_s: float = 0.1
    trim_length_s: float = 0.0
    choose: str = "random"

    @property
    def trimmed(self) -> bool:
        return self.trim != "none"


@dataclass(frozen=True)
class ModelSpec:
    """The AV-HMM used by the synthetic-from-audio condition.

    Parameters
    ----------
    path : str, optional
        Protocol path string of the AV-HMM file; empty when no model is given.
    """

    path: str = ""

    @property
    def given(self) -> bool:
        return bool(self.path)


@dataclass(frozen=True)
class Protocol:
    """A validated experiment protocol (fields documented in ``docs/protocols.md``).

    Parameters
    ----------
    name : str
        ASCII name, used in file names and the store.
    sha256 : str
        Hex sha256 of the protocol text.
    response : ResponseSet
        The response alternatives.
    conditions : tuple of str
        The conditions presented (see :data:`CONDITIONS`).
    snrs_db : tuple of float
        The SNRs in dB (the adaptive grid for an adaptive protocol).
    repetitions : int
        Times each clip is presented to a participant.
    randomisation : str
        ``"full"`` or ``"blocked_by_snr"``.
    practice_trials : int
        Practice trials before the main ones (0 = none).
    practice_feedback : bool
        Whether practice answers are marked right or wrong.
    break_every : int
        A break after every this many trials (0 = none).
    participants : int
        Planned number of participants.
    participant_fields : tuple of FieldSpec
        The fields of the participant dialog.
    seed : int
        Master seed of noise, token choice and trial orders.
    instructions : str
        Text of the instruction screen.
    description : str, optional
        Free text.
    practice_condition : str, optional
        Condition of the practice clips (default ``"natural"``).
    practice_snr_db : float or None, optional
        SNR of the practice clips; None: the highest SNR.
    audio_only_show : str, optional
        What the audio-only condition shows: ``"blank"`` (default) or ``"still_head"``.
    noise : NoiseSpec, optional
        The masking noise.
    output : OutputSpec, optional
        Size, rate and encoding of the clips.
    head : HeadSpec, optional
        The head of the synthetic conditions.
    tokens : TokenSpec or None, optional
        Where the tokens come from (the parser requires it).
    model : ModelSpec, optional
        The AV-HMM of the synthetic-from-audio condition.
    path : pathlib.Path or None, optional
        The protocol file, or None when parsed from text.
    text : str, optional
        The protocol's TOML text.
    procedure : str, optional
        ``"fixed"`` (default) or ``"adaptive"``.
    adaptive : AdaptiveSpec or None, optional
        The adaptive tracks' settings (adaptive protocols only).
    """

    name: str
    sha256: str
    response: ResponseSet
    conditions: tuple[str, ...]
    snrs_db: tuple[float, ...]
    repetitions: int
    randomisation: str
    practice_trials: int
    practice_feedback: bool
    break_every: int
    participants: int
    participant_fields: tuple[FieldSpec, ...]
    seed: int
    instructions: str
    description: str = ""
    practice_condition: str = "natural"
    practice_snr_db: float | None = None
    audio_only_show: str = "blank"
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    output: OutputSpec = field(default_factory=OutputSpec)
    head: HeadSpec = field(default_factory=HeadSpec)
    tokens: TokenSpec | None = None
    model: ModelSpec = field(default_factory=ModelSpec)
    path: Path | None = None
    text: str = ""
    procedure: str = "fixed"
    adaptive: AdaptiveSpec | None = None

    @property
    def is_adaptive(self) -> bool:
        """``procedure = "adaptive"``: one SNR track per condition (``snrs_db`` is its grid)."""
        return self.procedure == "adaptive"

    @property
    def base_dir(self) -> Path:
        """Folder that relative paths of the protocol are resolved against."""
        return self.path.parent if self.path is not None else Path.cwd()

    def resolve_path(self, value: str) -> Path:
        """Resolve a path string of the protocol (``data:REL``, relative or absolute)."""
        return resolve_protocol_path(value, self.base_dir)

    @property
    def needs_model(self) -> bool:
        return any(c in NEEDS_MODEL for c in self.conditions)

    @property
    def needs_head(self) -> bool:
        return any(c in NEEDS_HEAD for c in self.conditions) or (
            "audio_only" in self.conditions and self.audio_only_show == "still_head"
        )

    @property
    def n_main_trials(self) -> int:
        """Trials per participant if every label has one token (tokens x conditions x SNRs).

        Adaptive protocols: the most trials a session can have (conditions x max_trials).
        """
        if self.is_adaptive and self.adaptive is not None:
            return len(self.conditions) * self.adaptive.max_trials
        return (
            len(self.response.labels) * len(self.conditions) * len(self.snrs_db) * self.repetitions
        )


def resolve_protocol_path(value: str, base_dir: Path) -> Path:
    """``data:REL`` -> the data folder; relative -> ``base_dir``; absolute -> itself.

    Parameters
    ----------
    value : str
        A path string of a protocol (``~`` is expanded).
    base_dir : pathlib.Path
        Folder that relative paths are resolved against.

    Returns
    -------
    pathlib.Path
        The resolved path.
    """
    if value.startswith("data:"):
        from avhead.data import data_dir

        return data_dir() / value[len("data:") :]
    path = Path(value).expanduser()
    return path if path.is_absolute() else (base_dir / path)
