"""The GRID audio-visual corpus (Cooke et al. 2006): clips, word alignments, sentence grammar.

Alignment files list ``start end word`` per line in units of 1/25000 s (1000 units = one video
frame at 25 fps); ``sil`` and ``sp`` mark silence. Every sentence follows the grammar
command-colour-preposition-letter-digit-adverb, which the clip id spells (``bbaf2n`` = "bin blue
at f two now").
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from avhead.corpus.format import Word
from avhead.errors import CorpusError

__all__ = [
    "ALIGN_UNITS_PER_SECOND",
    "SILENCE",
    "GRAMMAR",
    "GridClip",
    "read_alignment",
    "sentence_from_id",
    "list_grid_clips",
]

ALIGN_UNITS_PER_SECOND = 25000.0
SILENCE = frozenset({"sil", "sp"})

#: Position in the sentence -> {id character: word}. The letter slot is any letter but w.
GRAMMAR: tuple[tuple[str, dict[str, str]], ...] = (
    ("command", {"b": "bin", "l": "lay", "p": "place", "s": "set"}),
    ("colour", {"b": "blue", "g": "green", "r": "red", "w": "white"}),
    ("preposition", {"a": "at", "b": "by", "i": "in", "w": "with"}),
    ("letter", {c: c for c in "abcdefghijklmnopqrstuvxyz"}),
    (
        "digit",
        dict(
            zip(
                "0123456789",
                ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine"),
                strict=True,
            )
        ),
    ),
    ("adverb", {"a": "again", "n": "now", "p": "please", "s": "soon"}),
)


@dataclass(frozen=True)
class GridClip:
    """One GRID sentence: its clip, alignment and the aligned words (silences excluded).

    Parameters
    ----------
    id : str
        The clip id (e.g. ``"bbaf2n"``).
    speaker : str
        The speaker folder (e.g. ``"s1"``).
    video : Path
        The ``.mpg`` video.
    alignment : Path
        The ``.align`` file.
    words : tuple of Word
        The aligned words, silences excluded.
    """

    id: str
    speaker: str
    video: Path
    alignment: Path
    words: tuple[Word, ...]

    @property
    def sentence(self) -> tuple[str, ...]:
        return tuple(w.word for w in self.words)

    def word_at(self, slot: str) -> Word:
        """The aligned word in a grammar slot (``"letter"``, ``"digit"``, ...)."""
        slots = [name for name, _ in GRAMMAR]
        if slot not in slots:
            raise CorpusError(
                f"unknown GRID grammar slot {slot!r} (expected one of {', '.join(slots)})"
            )
        if len(self.words) != len(GRAMMAR):
            raise CorpusError(
                f"{self.alignment}: expected {len(GRAMMAR)} words, found "
                f"{len(self.words)}: {' '.join(self.sentence)}"
            )
        return self.words[slots.index(slot)]


def read_alignment(path: str | Path, *, include_silence: bool = False) -> tuple[Word, ...]:
    """Read a GRID ``.align`` file; times in seconds.

    Parameters
    ----------
    path : str or Path
        The ``.align`` file.
    include_silence : bool
        Keep the ``sil`` and ``sp`` entries; default False.

    Returns
    -------
    tuple of Word
        The aligned words, in order.

    Raises
    ------
    CorpusError
        If the file cannot be read, a line is malformed, times decrease, or it holds no words.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise CorpusError(f"cannot read GRID alignment {path}: {exc}") from exc
    words = []
    previous_end = 0.0
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        parts = line.split()
        if len(parts) != 3 or not parts[0].isdigit() or not parts[1].isdigit():
            raise CorpusError(
                f"{path}, line {lineno}: expected 'start end word' with integer "
                f"times, found {line.strip()!r}"
            )
        start, end = int(parts[0]) / ALIGN_UNITS_PER_SECOND, int(parts[1]) / ALIGN_UNITS_PER_SECOND
        if end < start or start < previous_end - 1e-9:
            raise CorpusError(
                f"{path}, line {lineno}: times must increase, found "
                f"{parts[0]} {parts[1]} after an end of "
                f"{previous_end * ALIGN_UNITS_PER_SECOND:.0f}"
            )
        previous_end = end
        if include_silence or parts[2] not in SILENCE:
            words.append(Word(start, end, parts[2]))
    if not words:
        raise CorpusError(f"{path}: no words in the alignment")
    return tuple(words)


def sentence_from_id(clip_id: str) -> tuple[str, ...]:
    """Decode a GRID clip id into its six words (``"bbaf2n"`` -> bin blue at f two now).

    Parameters
    ----------
    clip_id : str
        Six characters, one per grammar slot.

    Returns
    -------
    tuple of str
        The six words.

    Raises
    ------
    CorpusError
        If the id has the wrong length or a character is not valid for its slot.
    """
    if len(clip_id) != len(GRAMMAR):
        raise CorpusError(f"GRID clip id must have {len(GRAMMAR)} characters, got {clip_id!r}")
    words = []
    for char, (slot, table) in zip(clip_id, GRAMMAR, strict=True):
        if char not in table:
            raise CorpusError(f"GRID clip id {clip_id!r}: {char!r} is not a valid {slot}")
        words.append(table[char])
    return tuple(words)


def list_grid_clips(root: str | Path | None = None, *, speaker: str = "s1") -> list[GridClip]:
    """Every clip of a speaker that has both a video and an alignment, sorted by id.

    ``root`` is the GRID folder (default ``grid/`` of the reference data), holding
    ``<speaker>/video/<id>.mpg`` and ``<speaker>/align/<id>.align``.

    Parameters
    ----------
    root : str or Path, optional
        The GRID folder; default ``grid/`` of the reference data.
    speaker : str
        The speaker folder; default ``"s1"``.

    Returns
    -------
    list of GridClip
        The clips, sorted by id.

    Raises
    ------
    CorpusError
        If there are no videos, a video has no alignment, or an alignment is malformed.
    """
    if root is None:
        from avhead.data import data_path

        root = data_path("grid")
    folder = Path(root) / speaker
    videos = {p.stem: p for p in sorted((folder / "video").glob("*.mpg"))}
    if not videos:
        raise CorpusError(f"no GRID clips found in {folder / 'video'} (expected <id>.mpg files)")
    clips = []
    missing = []
    for clip_id, video in videos.items():
        align = folder / "align" / f"{clip_id}.align"
        if not align.is_file():
            missing.append(clip_id)
            continue
        clips.append(
            GridClip(
                id=clip_id,
                speaker=speaker,
                video=video,
                alignment=align,
                words=read_alignment(align),
            )
        )
    if missing:
        raise CorpusError(
            f"{len(missing)} GRID clips in {folder / 'video'} have no alignment in "
            f"{folder / 'align'}: {', '.join(missing[:5])}"
            f"{' ...' if len(missing) > 5 else ''}"
        )
    return clips
