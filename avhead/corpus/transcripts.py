"""Transcripts of a user's own clips: plain text, GRID ``.align`` files or word CSVs.

For a clip ``talk01.mp4`` the builder looks for, in this order, ``talk01.align``,
``talk01.csv`` and ``talk01.txt`` in the transcript folder:

``.align``
    GRID word alignment: ``start end word`` per line, times in units of 1/25000 s
    (``sil``/``sp`` silences are dropped).
``.csv``
    ``start,end,word`` per row, times in seconds from the start of the clip (sample 0 = the
    first video frame); an optional header row ``start,end,word``; quote words that hold
    commas.
``.txt``
    The words spoken, as plain UTF-8 text (no times): stored as the utterance's text only.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

from avhead.corpus.format import Word
from avhead.corpus.grid import read_alignment
from avhead.errors import CorpusError

__all__ = [
    "Transcript",
    "TRANSCRIPT_SUFFIXES",
    "find_transcript",
    "read_transcript",
    "read_word_csv",
]

#: Transcript kinds in the order they are looked for.
TRANSCRIPT_SUFFIXES = (".align", ".csv", ".txt")


@dataclass(frozen=True)
class Transcript:
    """What was said in a clip: the text and, when the file has times, the aligned words.

    Parameters
    ----------
    path : Path
        The transcript file.
    kind : {"align", "csv", "txt"}
        Its kind.
    text : str
        The words spoken, separated by single spaces.
    words : tuple of Word
        The aligned words (empty for ``"txt"``).
    """

    path: Path
    kind: str  # "align" | "csv" | "txt"
    text: str
    words: tuple[Word, ...] = ()


def find_transcript(folder: str | Path, stem: str) -> Path | None:
    """The transcript file of clip ``stem`` in ``folder`` (see the module docstring), or None.

    Parameters
    ----------
    folder : str or Path
        Where to look.
    stem : str
        The clip's file name without suffix.

    Returns
    -------
    Path or None
        The first existing ``stem.align``, ``stem.csv`` or ``stem.txt``, or None.
    """
    for suffix in TRANSCRIPT_SUFFIXES:
        candidate = Path(folder) / f"{stem}{suffix}"
        if candidate.is_file():
            return candidate
    return None


def read_transcript(path: str | Path) -> Transcript:
    """Read a ``.align``, ``.csv`` or ``.txt`` transcript (the kind is taken from the suffix).

    Parameters
    ----------
    path : str or Path
        The transcript file.

    Returns
    -------
    Transcript
        Its text and aligned words.

    Raises
    ------
    CorpusError
        If the suffix is unknown or the file is unreadable, empty or malformed.
    """
    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    if kind == "align":
        words = read_alignment(path)
    elif kind == "csv":
        words = read_word_csv(path)
    elif kind == "txt":
        try:
            text = " ".join(path.read_text(encoding="utf-8").split())
        except (OSError, UnicodeDecodeError) as exc:
            raise CorpusError(f"cannot read transcript {path}: {exc}") from exc
        if not text:
            raise CorpusError(f"transcript {path} is empty: expected the words spoken")
        return Transcript(path=path, kind="txt", text=text)
    else:
        raise CorpusError(
            f"transcript {path}: expected a file ending in "
            f"{', '.join(TRANSCRIPT_SUFFIXES)}, got {path.suffix or 'no suffix'}"
        )
    return Transcript(path=path, kind=kind, text=" ".join(w.word for w in words), words=words)


def _seconds(value: str) -> float | None:
    try:
        t = float(value)
    except ValueError:
        return None
    return t if math.isfinite(t) else None


def read_word_csv(path: str | Path) -> tuple[Word, ...]:
    """Read ``start,end,word`` rows (seconds); see the module docstring.

    Parameters
    ----------
    path : str or Path
        The CSV file (UTF-8).

    Returns
    -------
    tuple of Word
        The aligned words, in order.

    Raises
    ------
    CorpusError
        If the file cannot be read, a row is malformed, times decrease, or it holds no words.
    """
    path = Path(path)
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CorpusError(f"cannot read word alignment {path}: {exc}") from exc
    words: list[Word] = []
    previous_end = 0.0
    for lineno, row in enumerate(rows, start=1):
        if not row or all(not cell.strip() for cell in row):
            continue
        cells = [cell.strip() for cell in row]
        if lineno == 1 and [c.lower() for c in cells] == ["start", "end", "word"]:
            continue
        if len(cells) != 3:
            raise CorpusError(
                f"{path}, line {lineno}: expected 3 fields start,end,word, found {len(cells)}: "
                f"{','.join(cells)!r}"
            )
        start, end = _seconds(cells[0]), _seconds(cells[1])
        if start is None or end is None:
            raise CorpusError(
                f"{path}, line {lineno}: expected times in seconds, found {cells[0]!r} and "
                f"{cells[1]!r}"
            )
        if not cells[2]:
            raise CorpusError(f"{path}, line {lineno}: the word is empty")
        if start < 0 or end < start or start < previous_end - 1e-9:
            raise CorpusError(
                f"{path}, line {lineno}: times must be >= 0 and increase, found "
                f"{start:g}-{end:g} after an end of {previous_end:g}"
            )
        previous_end = end
        words.append(Word(start, end, cells[2]))
    if not words:
        raise CorpusError(f"{path}: no words in the alignment")
    return tuple(words)
