"""Token sources: the syllables that become stimuli, and the check that they are unseen.

Two sources (``[tokens] source`` of a protocol, see ``docs/protocols.md``):

- ``folder``: a folder of the user's own recordings (video with sound, one syllable per file),
  labelled by the file name (the ``(?P<label>...)`` group of ``pattern`` applied to the stem) or
  by a CSV with columns ``file,label`` and optionally ``start_s,end_s`` to cut a segment;
- ``grid``: GRID letter words, cut from the sentences of one speaker with the word alignments
  plus ``margin_before_s`` / ``margin_after_s`` (the cut snaps outwards to video frames).

A :class:`Token` names its source utterance, so that :func:`check_unseen` can refuse tokens
from utterances the AV-HMM was trained on (:class:`TrainingSet`, from the corpus manifest's
train split or from what the model file records) and say which ones overlap.

:func:`load_token_media` decodes a token's frames and mono audio, cut on frame boundaries,
resampled to the output frame rate and sample rate, with 5 ms raised-cosine fades at the cuts.
"""

from __future__ import annotations

import csv
import logging
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perceptual.errors import StimulusError

__all__ = [
    "Token",
    "TokenMedia",
    "TrainingSet",
    "folder_tokens",
    "grid_tokens",
    "tokens_from_protocol",
    "select_per_label",
    "check_unseen",
    "load_token_audio",
    "load_token_media",
    "exclude_training",
]

_log = logging.getLogger(__name__)
EDGE_FADE_S = 0.005


@dataclass(frozen=True)
class Token:
    """One syllable token.

    ``start_s``/``end_s`` delimit the part of ``video`` that is the token (``None``: the whole
    file); ``word`` is the aligned word span for GRID tokens (before margins).

    Parameters
    ----------
    id : str
        Unique token id (the file stem, or ``utterance:word`` for GRID).
    label : str
        The response label the token is an instance of.
    video : pathlib.Path
        The recording holding the token.
    utterance : str
        Id of the utterance it comes from (checked against the training set).
    start_s, end_s : float or None, optional
        Start and end of the token in ``video``, in seconds; None: the file's start or end.
    word_start_s, word_end_s : float or None, optional
        GRID: the aligned word span in seconds, before margins; None otherwise.
    """

    id: str
    label: str
    video: Path
    utterance: str
    start_s: float | None = None
    end_s: float | None = None
    word_start_s: float | None = None
    word_end_s: float | None = None


@dataclass(frozen=True)
class TokenMedia:
    """A token's frames and audio at the output rates (``audio`` covers exactly the frames).

    Parameters
    ----------
    frames : numpy.ndarray, shape (n_frames, h, w, 3)
        The frames at ``fps``, uint8 RGB.
    audio : numpy.ndarray, shape (n_samples,)
        Mono float64 audio, ``n_samples = round(n_frames / fps * sample_rate)``.
    fps : float
        Frame rate of ``frames``.
    sample_rate : int
        Sample rate of ``audio``, in Hz.
    source_frames : numpy.ndarray, shape (n_frames,)
        Index of the source frame shown at each frame.
    source_fps : float, optional
        Frame rate of the source video (default 25).
    """

    frames: np.ndarray  # (n_frames, h, w, 3) uint8
    audio: np.ndarray  # (n_samples,) float64 mono, n_samples = round(n_frames / fps * rate)
    fps: float
    sample_rate: int
    source_frames: np.ndarray  # (n_frames,) index of the source frame shown at each frame
    source_fps: float = 25.0  # frame rate of the source video

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])


@dataclass(frozen=True)
class TrainingSet:
    """The utterances an AV-HMM was trained on, and where that list came from.

    Parameters
    ----------
    ids : frozenset of str
        Utterance ids of the training data.
    sources : frozenset of str, optional
        Stems of the source files of those utterances.
    origin : str, optional
        Where the list came from, for messages (``"split 'train' of corpus ..."``).
    """

    ids: frozenset[str]
    sources: frozenset[str] = frozenset()  # stems of the source files
    origin: str = ""

    def overlaps(self, token: Token) -> bool:
        stem = token.utterance
        if stem in self.ids or stem in self.sources or token.video.stem in self.sources:
            return True
        return any(i.endswith(("_" + stem, "-" + stem, "/" + stem, ":" + stem)) for i in self.ids)

    @classmethod
    def from_corpus(cls, root: str | Path, *, split: str = "train") -> TrainingSet:
        """The utterances of ``split`` in a corpus folder (``avhead.corpus.format``)."""
        from avhead.corpus.format import Corpus
        from avhead.errors import CorpusError

        try:
            corpus = Corpus.open(root)
        except CorpusError as exc:
            raise StimulusError(f"cannot read the training corpus: {exc}") from exc
        utts = [u for u in corpus.utterances if u.split == split]
        return cls(
            ids=frozenset(u.id for u in utts),
            sources=frozenset(Path(u.source).stem for u in utts if u.source),
            origin=f"split {split!r} of corpus {root}",
        )

    @classmethod
    def from_ids(cls, ids: Iterable[str], *, origin: str) -> TrainingSet:
        ids = [str(i) for i in ids]
        return cls(
            ids=frozenset(ids),
            sources=frozenset(Path(i).stem for i in ids),
            origin=origin,
        )


def check_unseen(tokens: Sequence[Token], training: TrainingSet) -> None:
    """Raise :class:`StimulusError` naming every token whose utterance was used in training.

    Parameters
    ----------
    tokens : sequence of Token
        The tokens to check.
    training : TrainingSet
        The model's training utterances.

    Raises
    ------
    StimulusError
        If any token overlaps ``training``.
    """
    bad = [t for t in tokens if training.overlaps(t)]
    if bad:
        utts = sorted({t.utterance for t in bad})
        shown = ", ".join(utts[:12]) + (f" and {len(utts) - 12} more" if len(utts) > 12 else "")
        raise StimulusError(
            f"{len(bad)} tokens come from {len(utts)} utterances the AV-HMM was trained on "
            f"({training.origin}): {shown}; stimuli must be unseen by the model "
            "(set [tokens] exclude_training = true to drop them, or use held-out recordings)"
        )


def exclude_training(
    tokens: Sequence[Token], training: TrainingSet
) -> tuple[list[Token], list[Token]]:
    """Split ``tokens`` into (unseen, dropped) with respect to ``training``.

    Parameters
    ----------
    tokens : sequence of Token
        The tokens to split.
    training : TrainingSet
        The model's training utterances.

    Returns
    -------
    unseen : list of Token
        Tokens that do not overlap ``training``, in input order.
    dropped : list of Token
        Tokens that do, in input order.
    """
    keep, drop = [], []
    for t in tokens:
        (drop if training.overlaps(t) else keep).append(t)
    return keep, drop


# --------------------------------------------------------------------------------------------
# Sources
# --------------------------------------------------------------------------------------------


def folder_tokens(
    folder: str | Path,
    *,
    labels: Sequence[str],
    labelling: str = "filename",
    pattern: str = r"^(?P<label>[A-Za-z]+)",
    csv_path: str | Path | None = None,
    extensions: Sequence[str] = (".mp4", ".mov", ".mkv", ".avi", ".mpg", ".webm"),
) -> list[Token]:
    """Tokens from a folder of recordings (one syllable per file, or segments from a CSV).

    Parameters
    ----------
    folder : path
    labels : sequence of str
        The protocol's response labels; every token's label must be one of them.
    labelling : {"filename", "csv"}
    pattern : str
        Regex with a named group ``label``, matched against the file stem.
    csv_path : path, optional
        For ``"csv"``: columns ``file`` (relative to ``folder``), ``label``, optional
        ``start_s``, ``end_s``.
    extensions : sequence of str
        Which files are recordings (``"filename"`` labelling).

    Returns
    -------
    list of Token
        One token per recording (or CSV row).

    Raises
    ------
    StimulusError
        If ``folder`` does not exist or holds no recordings, a file has no valid label, the
        CSV is missing or invalid, or ``labelling`` is unknown.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise StimulusError(f"token folder {folder} does not exist")
    allowed = set(labels)
    tokens: list[Token] = []
    if labelling == "filename":
        rx = re.compile(pattern)
        exts = {e.lower() for e in extensions}
        files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in exts)
        if not files:
            raise StimulusError(
                f"token folder {folder} holds no recordings (looked for {', '.join(sorted(exts))})"
            )
        unlabelled = []
        for p in files:
            m = rx.search(p.stem)
            label = m.group("label") if m else None
            if label is None or label not in allowed:
                unlabelled.append(f"{p.name} -> {label!r}")
                continue
            tokens.append(Token(id=p.stem, label=label, video=p, utterance=p.stem))
        if unlabelled:
            raise StimulusError(
                f"{len(unlabelled)} recordings in {folder} have no valid label from the pattern "
                f"{pattern!r} (labels: {', '.join(labels)}): {', '.join(unlabelled[:8])}"
            )
    elif labelling == "csv":
        if csv_path is None:
            raise StimulusError('labelling = "csv" needs a CSV file (tokens.csv)')
        tokens = _csv_tokens(folder, Path(csv_path), allowed)
    else:
        raise StimulusError(f"labelling must be 'filename' or 'csv', got {labelling!r}")
    return tokens


def _csv_tokens(folder: Path, csv_path: Path, allowed: set[str]) -> list[Token]:
    if not csv_path.is_file():
        raise StimulusError(f"token label file {csv_path} does not exist")
    try:
        with open(csv_path, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise StimulusError(f"cannot read token label file {csv_path}: {exc}") from exc
    if not rows or not {"file", "label"} <= set(rows[0]):
        raise StimulusError(
            f"{csv_path}: expected a header with columns file,label (optional start_s,end_s), "
            f"found {list(rows[0]) if rows else 'no rows'}"
        )
    tokens = []
    seen: set[str] = set()
    for lineno, row in enumerate(rows, start=2):
        where = f"{csv_path}, line {lineno}"
        file, label = (row.get("file") or "").strip(), (row.get("label") or "").strip()
        if label not in allowed:
            raise StimulusError(
                f"{where}: label {label!r} is not a response label ({', '.join(sorted(allowed))})"
            )
        video = folder / file
        if not video.is_file():
            raise StimulusError(f"{where}: recording {video} does not exist")
        start, end = _opt_float(row.get("start_s"), where), _opt_float(row.get("end_s"), where)
        if start is not None and end is not None and not end > start >= 0:
            raise StimulusError(f"{where}: expected 0 <= start_s < end_s, got {start}, {end}")
        tid = Path(file).stem + (f":{start:g}-{end:g}" if start is not None else "")
        if tid in seen:
            raise StimulusError(f"{where}: token {tid!r} is listed twice")
        seen.add(tid)
        tokens.append(
            Token(
                id=tid,
                label=label,
                video=video,
                utterance=Path(file).stem,
                start_s=start,
                end_s=end,
            )
        )
    return tokens


def _opt_float(value: str | None, where: str) -> float | None:
    if value is None or not value.strip():
        return None
    try:
        out = float(value)
    except ValueError:
        raise StimulusError(f"{where}: expected a number of seconds, got {value!r}") from None
    if not math.isfinite(out):
        raise StimulusError(f"{where}: expected a finite number of seconds, got {value!r}")
    return out


def grid_tokens(
    root: str | Path,
    *,
    speaker: str,
    words: dict[str, str],
    margin_before_s: float = 0.05,
    margin_after_s: float = 0.05,
    fps: float = 25.0,
) -> list[Token]:
    """GRID letter words as tokens: for each label, every sentence whose letter is its word.

    Parameters
    ----------
    root : path
        The GRID folder holding ``<speaker>/video`` and ``<speaker>/align``.
    speaker : str
    words : dict
        label -> letter word in the alignments (``{"b": "b", ...}``).
    margin_before_s, margin_after_s : float
        Kept around the aligned word; the cut snaps outwards to the source video frames.
    fps : float
        Source frame rate (GRID: 25).

    Returns
    -------
    list of Token
        One token per sentence whose letter word is in ``words``, cut to the word plus
        margins; clips without a readable letter word are skipped with a warning.

    Raises
    ------
    StimulusError
        If the GRID clips cannot be listed.
    """
    from avhead.corpus.grid import list_grid_clips
    from avhead.errors import CorpusError

    try:
        clips = list_grid_clips(root, speaker=speaker)
    except CorpusError as exc:
        raise StimulusError(f"cannot list GRID tokens: {exc}") from exc
    by_word = {w: lab for lab, w in words.items()}
    tokens = []
    for clip in clips:
        try:
            word = clip.word_at("letter")
        except CorpusError as exc:
            _log.warning("skipping GRID clip %s: %s", clip.id, exc)
            continue
        label = by_word.get(word.word)
        if label is None:
            continue
        start = max(0.0, math.floor((word.start - margin_before_s) * fps + 1e-9) / fps)
        end = math.ceil((word.end + margin_after_s) * fps - 1e-9) / fps
        tokens.append(
            Token(
                id=f"{clip.id}:{word.word}",
                label=label,
                video=clip.video,
                utterance=clip.id,
                start_s=start,
                end_s=end,
                word_start_s=word.start,
                word_end_s=word.end,
            )
        )
    return tokens


def tokens_from_protocol(protocol, *, training: TrainingSet | None = None) -> list[Token]:
    """The tokens a protocol asks for, with training utterances dropped or refused.

    ``training`` is required when ``exclude_training`` matters (a model is used); tokens of
    those utterances are dropped when ``[tokens] exclude_training`` is true, otherwise their
    presence is an error. Every response label must keep at least one token. (``max_per_label``
    is applied by :func:`select_per_label`.)

    Parameters
    ----------
    protocol : Protocol
        The protocol; its ``[tokens]`` section says where the tokens are.
    training : TrainingSet or None, optional
        The model's training utterances; None: no check.

    Returns
    -------
    list of Token
        The tokens, sorted by id.

    Raises
    ------
    StimulusError
        If the protocol has no ``[tokens]``, the source cannot be read, a training utterance
        remains with ``exclude_training = false``, or a label is left with no token.
    """
    spec = protocol.tokens
    if spec is None:
        raise StimulusError(f"protocol {protocol.name} has no [tokens] section")
    labels = protocol.response.labels
    if spec.source == "grid":
        words = dict(spec.words) or {lab: lab for lab in labels}
        tokens = grid_tokens(
            protocol.resolve_path(spec.path),
            speaker=spec.speaker,
            words=words,
            margin_before_s=spec.margin_before_s,
            margin_after_s=spec.margin_after_s,
        )
    else:
        tokens = folder_tokens(
            protocol.resolve_path(spec.path),
            labels=labels,
            labelling=spec.labelling,
            pattern=spec.pattern,
            csv_path=protocol.resolve_path(spec.csv) if spec.csv else None,
            extensions=spec.extensions,
        )
    if training is not None:
        if spec.exclude_training:
            tokens, dropped = exclude_training(tokens, training)
            if dropped:
                _log.info(
                    "dropped %d tokens from utterances in the training data (%s)",
                    len(dropped),
                    training.origin,
                )
        check_unseen(tokens, training)
    tokens.sort(key=lambda t: t.id)
    missing = [lab for lab in labels if not any(t.label == lab for t in tokens)]
    if missing:
        raise StimulusError(
            f"no {'unseen ' if training is not None else ''}token for the labels "
            f"{', '.join(missing)} in {spec.source} source {spec.path}"
            + (f" after excluding the training data ({training.origin})" if training else "")
        )
    return tokens


def select_per_label(
    tokens: Sequence[Token], *, labels: Sequence[str], max_per_label: int, seed: int
) -> tuple[list[Token], list[Token]]:
    """Keep at most ``max_per_label`` tokens per label (seeded choice): (kept, spare).

    ``max_per_label = 0`` keeps every token. Both lists are sorted by token id.

    Parameters
    ----------
    tokens : sequence of Token
        The candidate tokens.
    labels : sequence of str
        The labels to keep tokens of; tokens of other labels are left out of both lists.
    max_per_label : int
        Most tokens kept per label; 0 or less keeps all.
    seed : int
        Seed of the choice.

    Returns
    -------
    kept : list of Token
        The chosen tokens.
    spare : list of Token
        The others of those labels.
    """
    if max_per_label <= 0:
        return sorted(tokens, key=lambda t: t.id), []
    rng = np.random.default_rng([seed, 7])
    kept, spare = [], []
    for lab in labels:
        mine = sorted((t for t in tokens if t.label == lab), key=lambda t: t.id)
        chosen = set(rng.permutation(len(mine))[:max_per_label].tolist())
        kept += [t for i, t in enumerate(mine) if i in chosen]
        spare += [t for i, t in enumerate(mine) if i not in chosen]
    return sorted(kept, key=lambda t: t.id), sorted(spare, key=lambda t: t.id)


# --------------------------------------------------------------------------------------------
# Media
# --------------------------------------------------------------------------------------------


def _segment(token: Token, n_src: int, src_fps: float, fps: float) -> tuple[int, int, int]:
    """(first source frame, stop source frame, number of output frames) of a token."""
    first = 0 if token.start_s is None else max(0, round(token.start_s * src_fps))
    stop = n_src if token.end_s is None else min(n_src, round(token.end_s * src_fps))
    if stop - first < 1:
        raise StimulusError(
            f"token {token.id}: the segment [{token.start_s}, {token.end_s}) s holds no frame "
            f"of {token.video} ({n_src} frames at {src_fps:g} fps)"
        )
    n_out = max(1, round((stop - first) / src_fps * fps))
    return first, stop, n_out


def _cut_audio(
    mono: np.ndarray,
    src_rate: int,
    first: int,
    stop: int,
    src_fps: float,
    n_out: int,
    fps: float,
    sample_rate: int,
) -> np.ndarray:
    from scipy.signal import resample_poly

    a0, a1 = round(first / src_fps * src_rate), round(stop / src_fps * src_rate)
    seg = mono[a0:a1]
    if seg.size < a1 - a0:  # audio shorter than the video: pad with silence
        seg = np.pad(seg, (0, a1 - a0 - seg.size))
    if src_rate != sample_rate:
        g = math.gcd(int(src_rate), int(sample_rate))
        seg = resample_poly(seg, sample_rate // g, src_rate // g)
    n_samples = round(n_out / fps * sample_rate)
    seg = seg[:n_samples] if seg.size >= n_samples else np.pad(seg, (0, n_samples - seg.size))
    fade = min(round(EDGE_FADE_S * sample_rate), n_samples // 2)
    seg = np.array(seg, dtype=np.float64)
    if fade > 0:
        ramp = 0.5 - 0.5 * np.cos(np.pi * (np.arange(fade) + 0.5) / fade)
        seg[:fade] *= ramp
        seg[n_samples - fade :] *= ramp[::-1]
    return seg


def load_token_audio(token: Token, *, fps: float, sample_rate: int) -> np.ndarray:
    """A token's mono audio at ``sample_rate``, exactly as :func:`load_token_media` cuts it.

    Parameters
    ----------
    token : Token
        The token to read.
    fps : float
        Output frame rate (the audio length is a whole number of its frames).
    sample_rate : int
        Output sample rate, in Hz.

    Returns
    -------
    numpy.ndarray, shape (n_samples,)
        Mono float64 audio, ``n_samples = round(n_frames / fps * sample_rate)``.

    Raises
    ------
    StimulusError
        If the video has no audio, cannot be read, or the segment holds no frame.
    """
    from avhead.errors import VideoError
    from avhead.video import probe, read_audio

    try:
        info = probe(token.video)
        if not info.has_audio:
            raise StimulusError(f"token {token.id}: {token.video} has no audio track")
        audio, src_rate = read_audio(token.video)
    except VideoError as exc:
        raise StimulusError(f"token {token.id}: {exc}") from exc
    first, stop, n_out = _segment(token, info.n_frames, info.fps, fps)
    return _cut_audio(
        audio.mean(axis=1).astype(np.float64),
        src_rate,
        first,
        stop,
        info.fps,
        n_out,
        fps,
        sample_rate,
    )


def load_token_media(token: Token, *, fps: float, sample_rate: int) -> TokenMedia:
    """Decode a token: its frames at ``fps`` and its mono audio at ``sample_rate``.

    The source is cut to ``[start_s, end_s)`` snapped to source frames, then resampled: each
    output frame shows the source frame covering its start time, and the audio is resampled to
    exactly ``round(n_frames / fps * sample_rate)`` samples (audio sample 0 = start of frame 0),
    with 5 ms raised-cosine fades at both ends.

    Parameters
    ----------
    token : Token
        The token to decode.
    fps : float
        Output frame rate.
    sample_rate : int
        Output sample rate, in Hz.

    Returns
    -------
    TokenMedia
        The frames, audio and source-frame indices.

    Raises
    ------
    StimulusError
        If the video cannot be read or the segment holds no frame.
    """
    from avhead.errors import VideoError
    from avhead.video import read_audio, read_video

    try:
        frames, _times, src_fps = read_video(token.video)
        audio, src_rate = read_audio(token.video)
    except VideoError as exc:
        raise StimulusError(f"token {token.id}: {exc}") from exc
    first, stop, n_out = _segment(token, frames.shape[0], src_fps, fps)
    idx = first + np.minimum(
        np.floor(np.arange(n_out) * src_fps / fps + 1e-6).astype(int), stop - first - 1
    )
    seg = _cut_audio(
        audio.mean(axis=1).astype(np.float64),
        src_rate,
        first,
        stop,
        src_fps,
        n_out,
        fps,
        sample_rate,
    )
    return TokenMedia(
        frames=frames[idx],
        audio=seg,
        fps=float(fps),
        sample_rate=int(sample_rate),
        source_frames=idx,
        source_fps=float(src_fps),
    )
