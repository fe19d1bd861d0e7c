"""The corpus format: per-utterance audio and visual parameters, with a manifest.

A corpus is a folder::

    CORPUS/
      corpus.json            manifest (format "avhead-corpus", version 1)
      audio/<id>.flac        mono speech, any sample rate; sample 0 is the start of video frame 0
      visual/<id>.npz        visual parameters, one row per video frame

``corpus.json`` holds ``fps``, ``visual_names`` (the columns of ``visual``, by default the four
Candide-3 mouth units AUV0, AUV11, AUV2, AUV14), free-form ``source`` and ``split`` descriptions,
and ``utterances``: a list of ``{"id", "split", "n_frames", "audio", "visual", "words",
"source"}`` where ``audio``/``visual`` are paths relative to the corpus folder, ``split`` is
``"train"`` or ``"test"`` (any name is allowed, these two are what the tools use), ``words`` is a
list of ``[start_s, end_s, word]`` (may be empty) and ``source`` is the clip it came from. An entry
may also hold ``info``, a free-form object (e.g. the builders' transcript text and lost-frame
fraction), and the manifest may hold further top-level fields (e.g. the builders' ``failed``
list), which readers ignore and :class:`CorpusWriter` keeps when it continues a corpus.

Each ``visual/<id>.npz`` holds ``visual`` (float, shape ``(n_frames, len(visual_names))``) and,
optionally, ``pose`` (``(n_frames, 6)``: rx, ry, rz in radians, scale, tx, ty in pixels),
``units`` with ``unit_names`` (every tracked animation unit), ``lost`` (bool per frame) and
``residual`` (tracker residual per frame).

Timing convention: video frame ``k`` covers ``[k / fps, (k + 1) / fps)`` seconds of the audio.

Writes are atomic (temporary file, then rename) and the manifest is rewritten after every
utterance, so an interrupted build leaves a valid corpus of the utterances finished so far.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from avhead._atomic import atomic_path, atomic_write_text
from avhead.errors import CorpusError
from avhead.validation import read_versioned_json

__all__ = [
    "CORPUS_FORMAT",
    "CORPUS_VERSION",
    "MANIFEST_NAME",
    "DEFAULT_VISUAL_NAMES",
    "Word",
    "VisualTrack",
    "Utterance",
    "Corpus",
    "CorpusWriter",
]

CORPUS_FORMAT = "avhead-corpus"
CORPUS_VERSION = 1
MANIFEST_NAME = "corpus.json"
DEFAULT_VISUAL_NAMES = ("AUV0", "AUV11", "AUV2", "AUV14")


@dataclass(frozen=True)
class Word:
    """One aligned word: times in seconds from the start of the audio.

    Parameters
    ----------
    start : float
        Start time, in seconds.
    end : float
        End time, in seconds.
    word : str
        The word.
    """

    start: float
    end: float
    word: str


@dataclass(frozen=True)
class VisualTrack:
    """The visual parameters of one utterance (see the module docstring for the fields).

    Parameters
    ----------
    visual : ndarray, shape (n_frames, n_visual)
        The visual parameters, one row per video frame.
    names : tuple of str
        Names of the columns of ``visual``.
    pose : ndarray, shape (n_frames, 6), optional
        rx, ry, rz in radians, scale, tx, ty in pixels.
    units : ndarray, shape (n_frames, n_units), optional
        Every tracked animation unit.
    unit_names : tuple of str
        Names of the columns of ``units``.
    lost : ndarray of bool, shape (n_frames,), optional
        Frames where tracking was lost.
    residual : ndarray, shape (n_frames,), optional
        Tracker residual per frame.
    """

    visual: np.ndarray
    names: tuple[str, ...]
    pose: np.ndarray | None = None
    units: np.ndarray | None = None
    unit_names: tuple[str, ...] = ()
    lost: np.ndarray | None = None
    residual: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.visual.shape[0])


@dataclass(frozen=True)
class Utterance:
    """A manifest entry; :meth:`load_audio` and :meth:`load_visual` read its files.

    Parameters
    ----------
    id : str
        The utterance id.
    split : str
        Its split (``"train"``, ``"test"``, ...).
    n_frames : int
        Number of video frames.
    audio_path : Path
        The audio file.
    visual_path : Path
        The ``.npz`` file of the visual parameters.
    fps : float
        Video frame rate, in frames per second.
    words : tuple of Word
        Word alignment (may be empty).
    source : str or None
        The clip the utterance came from.
    info : dict
        Free-form information of the manifest entry.
    """

    id: str
    split: str
    n_frames: int
    audio_path: Path
    visual_path: Path
    fps: float
    words: tuple[Word, ...] = ()
    source: str | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return self.n_frames / self.fps

    def load_audio(self) -> tuple[np.ndarray, int]:
        """Return ``(waveform, sample_rate)``, mono float32 in [-1, 1]."""
        import soundfile as sf

        try:
            data, rate = sf.read(self.audio_path, dtype="float32", always_2d=True)
        except Exception as exc:  # soundfile raises LibsndfileError / RuntimeError / OSError
            raise CorpusError(
                f"cannot read audio of utterance {self.id!r} from {self.audio_path}: {exc}"
            ) from exc
        return data.mean(axis=1), int(rate)

    def load_visual(self) -> VisualTrack:
        """Read the visual parameters; checks the frame count against the manifest."""
        try:
            with np.load(self.visual_path, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
        except Exception as exc:
            raise CorpusError(
                f"cannot read visual parameters of utterance {self.id!r} "
                f"from {self.visual_path}: {exc}"
            ) from exc
        if "visual" not in arrays:
            raise CorpusError(
                f"{self.visual_path}: expected an array 'visual', found {sorted(arrays)}"
            )
        visual = np.asarray(arrays["visual"], dtype=np.float64)
        if visual.ndim != 2 or visual.shape[0] != self.n_frames:
            raise CorpusError(
                f"{self.visual_path}: expected 'visual' of shape "
                f"({self.n_frames}, n_visual), found {visual.shape}"
            )
        names = tuple(str(n) for n in arrays.get("names", ()))
        return VisualTrack(
            visual=visual,
            names=names,
            pose=arrays.get("pose"),
            units=arrays.get("units"),
            unit_names=tuple(str(n) for n in arrays.get("unit_names", ())),
            lost=arrays.get("lost"),
            residual=arrays.get("residual"),
        )


@dataclass(frozen=True)
class Corpus:
    """An opened corpus folder (see :meth:`open`).

    Parameters
    ----------
    root : Path
        The corpus folder.
    fps : float
        Video frame rate, in frames per second.
    visual_names : tuple of str
        Names of the visual parameters (columns of every ``visual`` array).
    utterances : tuple of Utterance
        The manifest's utterances, in order.
    meta : dict
        The manifest's descriptive fields (``source``, ``split`` and any others).
    """

    root: Path
    fps: float
    visual_names: tuple[str, ...]
    utterances: tuple[Utterance, ...]
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def open(cls, root: str | Path) -> Corpus:
        """Open and validate the manifest of the corpus in ``root``."""
        root = Path(root)
        manifest_path = root / MANIFEST_NAME
        if root.exists() and not root.is_dir():
            raise CorpusError(f"corpus {root} is a file, not a corpus folder")
        if not root.is_dir():
            raise CorpusError(f"corpus folder {root} does not exist")
        if not manifest_path.is_file():
            raise CorpusError(f"{root} is not a corpus: expected a manifest {MANIFEST_NAME} in it")
        meta = read_versioned_json(
            manifest_path,
            format=CORPUS_FORMAT,
            version=CORPUS_VERSION,
            what="corpus",
            error=CorpusError,
        )
        fps = meta.get("fps")
        if not isinstance(fps, int | float) or not math.isfinite(fps) or fps <= 0:
            raise CorpusError(
                f"{manifest_path}: field 'fps' must be a positive number, found {fps!r}"
            )
        names = meta.get("visual_names")
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            raise CorpusError(
                f"{manifest_path}: field 'visual_names' must be a non-empty list "
                f"of strings, found {names!r}"
            )
        entries = meta.get("utterances")
        if not isinstance(entries, list):
            raise CorpusError(
                f"{manifest_path}: field 'utterances' must be a list, "
                f"found {type(entries).__name__}"
            )
        utterances = []
        seen: set[str] = set()
        for i, entry in enumerate(entries):
            utt = _parse_entry(entry, i, root, float(fps), manifest_path)
            if utt.id in seen:
                raise CorpusError(f"{manifest_path}: utterance id {utt.id!r} appears twice")
            seen.add(utt.id)
            utterances.append(utt)
        return cls(
            root=root,
            fps=float(fps),
            visual_names=tuple(names),
            utterances=tuple(utterances),
            meta=meta,
        )

    def split(self, name: str | None) -> list[Utterance]:
        """Utterances of one split (``None`` or ``"all"``: every utterance)."""
        if name in (None, "all"):
            return list(self.utterances)
        chosen = [u for u in self.utterances if u.split == name]
        if not chosen:
            found = sorted({u.split for u in self.utterances})
            raise CorpusError(
                f"corpus {self.root} has no utterance in split {name!r} "
                f"(splits found: {', '.join(found) or 'none'})"
            )
        return chosen

    def __getitem__(self, utt_id: str) -> Utterance:
        for utt in self.utterances:
            if utt.id == utt_id:
                return utt
        raise CorpusError(f"corpus {self.root} has no utterance {utt_id!r}")

    def __len__(self) -> int:
        return len(self.utterances)


def _parse_entry(entry: Any, index: int, root: Path, fps: float, manifest: Path) -> Utterance:
    where = f"{manifest}: utterances[{index}]"
    if not isinstance(entry, dict):
        raise CorpusError(f"{where}: expected an object, found {type(entry).__name__}")
    for key, kind in (
        ("id", str),
        ("split", str),
        ("n_frames", int),
        ("audio", str),
        ("visual", str),
    ):
        if not isinstance(entry.get(key), kind):
            raise CorpusError(
                f"{where}: field {key!r} must be {kind.__name__}, found {entry.get(key)!r}"
            )
    if entry["n_frames"] < 1:
        raise CorpusError(f"{where}: field 'n_frames' must be >= 1, found {entry['n_frames']}")
    words = []
    for w in entry.get("words", []):
        if not (isinstance(w, list | tuple) and len(w) == 3):
            raise CorpusError(f"{where}: each word must be [start_s, end_s, word], found {w!r}")
        words.append(Word(float(w[0]), float(w[1]), str(w[2])))
    info = entry.get("info", {})
    if not isinstance(info, dict):
        raise CorpusError(f"{where}: field 'info' must be an object, found {info!r}")
    return Utterance(
        id=entry["id"],
        split=entry["split"],
        n_frames=entry["n_frames"],
        audio_path=root / entry["audio"],
        visual_path=root / entry["visual"],
        fps=fps,
        words=tuple(words),
        source=entry.get("source"),
        info=info,
    )


_RESERVED = frozenset({"format", "version", "fps", "visual_names", "utterances"})


class CorpusWriter:
    """Write a corpus one utterance at a time; re-opening an existing folder resumes it.

    Parameters
    ----------
    root : path
        The corpus folder (created if missing).
    fps : float
        Video frame rate of every utterance.
    visual_names : sequence of str
        Column names of the ``visual`` arrays.
    source, split : dict, optional
        Free-form provenance and split description stored in the manifest.
    """

    def __init__(
        self,
        root: str | Path,
        *,
        fps: float,
        visual_names: Sequence[str] = DEFAULT_VISUAL_NAMES,
        source: dict[str, Any] | None = None,
        split: dict[str, Any] | None = None,
    ):
        self.root = Path(root)
        self.fps = float(fps)
        self.visual_names = tuple(visual_names)
        self._entries: dict[str, dict[str, Any]] = {}
        self._meta: dict[str, Any] = {"source": source or {}, "split": split or {}}
        #: add() rewrites the manifest at most this often (seconds; 0: after every utterance).
        #: A large corpus (tens of thousands of entries) built on a cluster sets it, so that the
        #: manifest rewrite does not become the bottleneck; flush() writes what is pending.
        self.flush_interval_s = 0.0
        self._last_flush = -math.inf
        if (self.root / MANIFEST_NAME).is_file():
            existing = Corpus.open(self.root)
            if abs(existing.fps - self.fps) > 1e-9 or existing.visual_names != self.visual_names:
                raise CorpusError(
                    f"{self.root}: existing corpus has fps={existing.fps} and visual_names="
                    f"{list(existing.visual_names)}; cannot continue it with fps={self.fps} "
                    f"and visual_names={list(self.visual_names)}"
                )
            for entry in existing.meta["utterances"]:
                self._entries[entry["id"]] = entry
            self._meta = {k: v for k, v in existing.meta.items() if k not in _RESERVED}
            self._meta["source"] = source if source is not None else existing.meta.get("source", {})
            self._meta["split"] = split if split is not None else existing.meta.get("split", {})

    def __contains__(self, utt_id: str) -> bool:
        return utt_id in self._entries

    @property
    def ids(self) -> list[str]:
        return list(self._entries)

    def entry(self, utt_id: str) -> dict[str, Any]:
        """A copy of the manifest entry of ``utt_id``."""
        if utt_id not in self._entries:
            raise CorpusError(f"{self.root}: no utterance {utt_id!r}")
        return json.loads(json.dumps(self._entries[utt_id]))

    @property
    def meta(self) -> dict[str, Any]:
        """A copy of the manifest's descriptive fields (``source``, ``split`` and any others)."""
        return json.loads(json.dumps(self._meta))

    def update_meta(self, **fields: Any) -> None:
        """Set top-level manifest fields (JSON values) and rewrite the manifest.

        ``source`` and ``split`` replace the descriptions given at construction; other names
        add fields (e.g. ``failed``). The fields of the format itself cannot be set.
        """
        reserved = sorted(set(fields) & _RESERVED)
        if reserved:
            raise CorpusError(
                f"manifest fields {reserved} belong to the corpus format and cannot be set"
            )
        try:
            self._meta.update(json.loads(json.dumps(fields, allow_nan=False)))
        except (TypeError, ValueError) as exc:
            raise CorpusError(f"manifest fields must hold finite JSON values only ({exc})") from exc
        self.flush()

    def add(
        self,
        utt_id: str,
        *,
        audio: np.ndarray,
        sample_rate: int,
        visual: np.ndarray,
        split: str = "train",
        words: Iterable[Word | Sequence[Any]] = (),
        source: str | None = None,
        pose: np.ndarray | None = None,
        units: np.ndarray | None = None,
        unit_names: Sequence[str] = (),
        lost: np.ndarray | None = None,
        residual: np.ndarray | None = None,
        info: dict[str, Any] | None = None,
    ) -> None:
        """Write one utterance's files and record it in the manifest (replacing a same id).

        ``info`` is stored as the entry's free-form ``info`` object (JSON values).
        """
        import soundfile as sf

        if not utt_id or "/" in utt_id or utt_id.startswith("."):
            raise CorpusError(f"utterance id must be a plain file name, got {utt_id!r}")
        try:
            info_json = json.loads(json.dumps(info or {}, allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise CorpusError(
                f"utterance {utt_id!r}: info must hold finite JSON values only ({exc})"
            ) from exc
        visual = np.asarray(visual, dtype=np.float64)
        if visual.ndim != 2 or visual.shape[1] != len(self.visual_names):
            raise CorpusError(
                f"utterance {utt_id!r}: expected visual of shape (n_frames, "
                f"{len(self.visual_names)}), got {visual.shape}"
            )
        audio = np.asarray(audio, dtype=np.float32)
        if audio.ndim != 1 or audio.size == 0:
            raise CorpusError(
                f"utterance {utt_id!r}: expected mono audio (1-D, non-empty), "
                f"got shape {audio.shape}"
            )
        n_frames = int(visual.shape[0])
        arrays: dict[str, np.ndarray] = {
            "visual": visual,
            "names": np.array(self.visual_names, dtype=str),
        }
        for key, value in (
            ("pose", pose),
            ("units", units),
            ("lost", lost),
            ("residual", residual),
        ):
            if value is not None:
                value = np.asarray(value)
                if value.shape[0] != n_frames:
                    raise CorpusError(
                        f"utterance {utt_id!r}: {key} has {value.shape[0]} rows, "
                        f"visual has {n_frames}"
                    )
                arrays[key] = value
        if unit_names:
            arrays["unit_names"] = np.array(list(unit_names), dtype=str)

        audio_rel, visual_rel = f"audio/{utt_id}.flac", f"visual/{utt_id}.npz"
        with atomic_path(self.root / audio_rel) as tmp:
            sf.write(tmp, np.clip(audio, -1.0, 1.0), int(sample_rate), format="FLAC")
        with atomic_path(self.root / visual_rel) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        self._entries[utt_id] = {
            "id": utt_id,
            "split": split,
            "n_frames": n_frames,
            "audio": audio_rel,
            "visual": visual_rel,
            "words": [
                [float(w.start), float(w.end), w.word]
                if isinstance(w, Word)
                else [float(w[0]), float(w[1]), str(w[2])]
                for w in words
            ],
            "source": source,
        }
        if info_json:
            self._entries[utt_id]["info"] = info_json
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()
        else:
            self._pending = True

    def set_splits(self, splits: dict[str, str]) -> None:
        """Reassign splits (``{utt_id: split}``) and rewrite the manifest."""
        for utt_id, split in splits.items():
            if utt_id not in self._entries:
                raise CorpusError(f"{self.root}: no utterance {utt_id!r} to assign a split to")
            self._entries[utt_id]["split"] = split
        self.flush()

    def flush(self) -> None:
        """Rewrite the manifest atomically."""
        manifest = {
            "format": CORPUS_FORMAT,
            "version": CORPUS_VERSION,
            "fps": self.fps,
            "visual_names": list(self.visual_names),
            **self._meta,
            "utterances": [self._entries[k] for k in sorted(self._entries)],
        }
        atomic_write_text(self.root / MANIFEST_NAME, json.dumps(manifest, indent=1) + "\n")
        self._last_flush = time.monotonic()
        self._pending = False

    @property
    def pending(self) -> bool:
        """Utterances added since the manifest was last written (see ``flush_interval_s``)."""
        return getattr(self, "_pending", False)
