"""The clips a corpus is built from: GRID sentences or a folder of the user's own videos."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from avhead.corpus.format import Word
from avhead.corpus.transcripts import find_transcript, read_transcript
from avhead.errors import CorpusError

__all__ = ["ClipSource", "VIDEO_SUFFIXES", "grid_sources", "video_sources", "check_sources"]

#: File suffixes taken as videos when scanning a folder (anything else FFmpeg reads can be
#: selected with ``suffixes``).
VIDEO_SUFFIXES = (
    ".mp4",
    ".m4v",
    ".mov",
    ".avi",
    ".mkv",
    ".webm",
    ".mpg",
    ".mpeg",
    ".mts",
    ".m2ts",
    ".ts",
    ".wmv",
    ".flv",
    ".3gp",
    ".ogv",
    ".dv",
    ".mxf",
)


@dataclass(frozen=True)
class ClipSource:
    """One clip to turn into an utterance.

    Parameters
    ----------
    id : str
        The utterance id (a plain file name).
    path : Path
        The video file.
    words : tuple of Word
        Aligned words (seconds from the first video frame); default none.
    text : str or None
        What was said (None when unknown).
    transcript : Path or None
        The file ``words`` and ``text`` came from.
    """

    id: str
    path: Path
    words: tuple[Word, ...] = ()
    text: str | None = None
    transcript: Path | None = None


def grid_sources(root: str | Path | None = None, *, speaker: str = "s1") -> list[ClipSource]:
    """Every clip of a GRID speaker with its word alignment (see :mod:`avhead.corpus.grid`).

    Parameters
    ----------
    root : str or Path, optional
        The GRID folder; default ``grid/`` of the reference data.
    speaker : str
        The speaker folder; default ``"s1"``.

    Returns
    -------
    list of ClipSource
        One per clip, sorted by id.

    Raises
    ------
    CorpusError
        If clips or alignments are missing or malformed.
    """
    from avhead.corpus.grid import list_grid_clips

    return [
        ClipSource(
            id=clip.id,
            path=clip.video,
            words=clip.words,
            text=" ".join(clip.sentence),
            transcript=clip.alignment,
        )
        for clip in list_grid_clips(root, speaker=speaker)
    ]


def video_sources(
    folder: str | Path,
    *,
    transcripts: str | Path | None = None,
    recursive: bool = False,
    suffixes: Sequence[str] = VIDEO_SUFFIXES,
) -> list[ClipSource]:
    """The videos in ``folder`` (ids = file names without suffix), sorted by id.

    Transcripts (see :mod:`avhead.corpus.transcripts`) are looked for in ``transcripts``
    (default: next to each video). Hidden files are ignored. Two videos with the same name
    (in different sub-folders, or with different suffixes) are an error: ids must be unique.

    Parameters
    ----------
    folder : str or Path
        The folder of videos.
    transcripts : str or Path, optional
        Folder of the transcripts; default the folder of each video.
    recursive : bool
        Also scan sub-folders; default False.
    suffixes : sequence of str
        File suffixes taken as videos (case-insensitive); default :data:`VIDEO_SUFFIXES`.

    Returns
    -------
    list of ClipSource
        One per video, sorted by id.

    Raises
    ------
    CorpusError
        If a folder does not exist, there are no videos, two videos share an id, or a
        transcript is malformed.
    """
    folder = Path(folder)
    if not folder.exists():
        raise CorpusError(f"video folder {folder} does not exist")
    if not folder.is_dir():
        raise CorpusError(f"{folder} is not a folder: expected a folder of videos")
    if transcripts is not None and not Path(transcripts).is_dir():
        raise CorpusError(f"transcript folder {transcripts} does not exist")
    wanted = {s.lower() if s.startswith(".") else f".{s.lower()}" for s in suffixes}
    pattern = "**/*" if recursive else "*"
    paths = sorted(
        p
        for p in folder.glob(pattern)
        if p.is_file()
        and p.suffix.lower() in wanted
        and not any(part.startswith(".") for part in p.relative_to(folder).parts)
    )
    if not paths:
        raise CorpusError(
            f"no videos in {folder}{' or its sub-folders' if recursive else ''}: expected "
            f"files ending in {', '.join(sorted(wanted))}"
        )
    by_id: dict[str, Path] = {}
    for path in paths:
        if path.stem in by_id:
            raise CorpusError(
                f"two videos would get the utterance id {path.stem!r}: {by_id[path.stem]} and "
                f"{path}; rename one (ids are file names without suffix)"
            )
        by_id[path.stem] = path
    sources = []
    for clip_id in sorted(by_id):
        path = by_id[clip_id]
        found = find_transcript(transcripts if transcripts is not None else path.parent, clip_id)
        if found is None:
            sources.append(ClipSource(id=clip_id, path=path))
            continue
        transcript = read_transcript(found)
        sources.append(
            ClipSource(
                id=clip_id,
                path=path,
                words=transcript.words,
                text=transcript.text,
                transcript=found,
            )
        )
    return sources


def check_sources(sources: Sequence[ClipSource]) -> None:
    """Ids must be non-empty, unique plain file names.

    Parameters
    ----------
    sources : sequence of ClipSource
        The clips.

    Raises
    ------
    CorpusError
        If there are no clips, or an id is empty, not a plain file name, or repeated.
    """
    if not sources:
        raise CorpusError("no clips to build a corpus from")
    seen: set[str] = set()
    for source in sources:
        if not source.id or "/" in source.id or source.id.startswith("."):
            raise CorpusError(
                f"clip {source.path}: utterance id must be a plain file name, got {source.id!r}"
            )
        if source.id in seen:
            raise CorpusError(f"utterance id {source.id!r} appears twice among the clips")
        seen.add(source.id)
