"""Token sources: the syllables that become stimuli, and the check that they are unseen.

Two sources (``[tokens] source`` of a protocol, see ``docs/protocols.md``):

- ``folder``: a folder of the user's own recordings (video with sound, one syllable per file),
  labelled by the file name (the ``(?P<label>...)`` group of ``pattern`` applied to the stem) or
  by a CSV with columns ``file,label`` and optionally ``start_s,end_s`` to cut a segment;
- ``grid``: GRID letter words, cut from the sentences of one speaker with the word alignments
  plus ``margin_before_s`` / ``margin_after_s`` (the cut snaps outwards to video frames).

Takes recorded inside longer clips (a syllable near 3 s of a 6-s take) are cut to their speech
with ``[tokens] trim = "energy"`` or ``"vad"`` (:func:`trim_tokens`): the onset and offset of the
loudest run of speech in the token's clean audio (:mod:`avhead.activity`) plus ``trim_before_s`` /
``trim_after_s``, or ``trim_length_s`` from the onset margin on; these cuts are exact to the
audio sample (the frames shown are those covering each output frame's time), so the speech of
every trimmed token starts ``trim_before_s`` after its first sample. Several takes of a label are
numbered (``Token.take``), counted, and ``max_per_label`` of them chosen by ``[tokens] choose``:
a seeded random choice, the first ones, or those of the best SNR.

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

from avhead.validation import check_option
from perceptual.errors import StimulusError

__all__ = [
    "Token",
    "TokenMedia",
    "TrainingSet",
    "folder_tokens",
    "grid_tokens",
    "tokens_from_protocol",
    "select_per_label",
    "trim_tokens",
    "number_takes",
    "count_takes",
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
    speech_start_s, speech_end_s : float or None, optional
        Trimmed tokens: the speech found, in seconds of the source file; None otherwise.
    snr_db : float or None, optional
        Trimmed tokens: the take's own speech-to-background ratio.
    take : int, optional
        1, 2, ... among the tokens of its label (0: not numbered).
    """

    id: str
    label: str
    video: Path
    utterance: str
    start_s: float | None = None
    end_s: float | None = None
    word_start_s: float | None = None
    word_end_s: float | None = None
    speech_start_s: float | None = None  # trimmed tokens: detected speech, source-file seconds
    speech_end_s: float | None = None
    snr_db: float | None = None  # the take's own speech-to-background ratio
    take: int = 0  # 1, 2, ... among the tokens of its label (0: not numbered)

    @property
    def exact(self) -> bool:
        """Cut at the exact sample (trimmed tokens) rather than on source frames."""
        return self.speech_start_s is not None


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
        check_option("labelling", labelling, ("filename", "csv"))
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
            f"{csv_path}: expected a header with columns file,label (optional start_s,end_s or "
            f"start,end), found {list(rows[0]) if rows else 'no rows'}"
        )
    for row in rows:  # start / end are accepted for start_s / end_s
        for short in ("start", "end"):
            if short in row and f"{short}_s" not in row:
                row[f"{short}_s"] = row.pop(short)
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


def trim_tokens(
    tokens: Sequence[Token],
    *,
    method: str = "energy",
    before_s: float = 0.1,
    after_s: float = 0.1,
    length_s: float = 0.0,
) -> list[Token]:
    """Cut every token to its speech plus margins (see the module docstring).

    The speech is the loudest run of speech activity (:func:`avhead.activity.speech_span`) in
    the token's part of its file (``start_s``/``end_s``, or all of it), on the clean track. The
    cut starts ``before_s`` before the onset (at the file's start if that is earlier) and ends
    ``after_s`` after the offset, or ``length_s`` after the start when ``length_s > 0``. Each
    token also gets its take's SNR (speech level over the file's noise floor).

    Parameters
    ----------
    tokens : sequence of Token
        The tokens to cut.
    method : {"energy", "vad"}
        Speech activity detection (:mod:`avhead.activity`).
    before_s, after_s : float
        Seconds kept before the onset and after the offset.
    length_s : float
        Total length of every token (0: to the offset plus ``after_s``).

    Returns
    -------
    list of Token
        The tokens with their cut (``start_s``, ``end_s``), speech and SNR.

    Raises
    ------
    StimulusError
        A token's file cannot be read, its segment holds no audio, or no speech is found.
    """
    from dataclasses import replace

    from avhead.activity import frame_levels, speech_span
    from avhead.errors import AvheadError
    from avhead.video import read_audio

    cache: dict[Path, tuple[np.ndarray, int]] = {}
    out = []
    for tok in tokens:
        if tok.video not in cache:
            try:
                audio, rate = read_audio(tok.video)
            except AvheadError as exc:
                raise StimulusError(f"token {tok.id}: {exc}") from exc
            cache.clear()  # one file at a time (tokens of one file are adjacent)
            cache[tok.video] = (audio.mean(axis=1).astype(np.float64), int(rate))
        mono, rate = cache[tok.video]
        seg_start = tok.start_s or 0.0
        seg_end = tok.end_s if tok.end_s is not None else mono.size / rate
        part = mono[round(seg_start * rate) : round(seg_end * rate)]
        if part.size < rate // 50:
            raise StimulusError(f"token {tok.id}: its segment of {tok.video} holds no audio")
        try:
            span = speech_span(part, sample_rate=rate, method=method)
        except AvheadError as exc:
            raise StimulusError(f"token {tok.id}: {exc}") from exc
        if span is None:
            raise StimulusError(
                f"token {tok.id}: no speech found in {tok.video} "
                f"[{seg_start:.3f}, {seg_end:.3f}] s (trim = {method!r}); check the recording "
                'or set [tokens] trim = "none"'
            )
        onset, offset = seg_start + span[0], seg_start + span[1]
        start = max(0.0, onset - before_s)
        end = start + length_s if length_s > 0 else offset + after_s
        levels = frame_levels(part, sample_rate=rate)
        out.append(
            replace(
                tok,
                start_s=round(start, 6),
                end_s=round(end, 6),
                speech_start_s=round(onset, 6),
                speech_end_s=round(offset, 6),
                snr_db=round(levels.snr_db, 3),
            )
        )
        _log.debug(
            "token %s: speech %.3f-%.3f s, cut %.3f-%.3f s", tok.id, onset, offset, start, end
        )
    return out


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
    if spec.trimmed:
        tokens = trim_tokens(
            tokens,
            method=spec.trim,
            before_s=spec.trim_before_s,
            after_s=spec.trim_after_s,
            length_s=spec.trim_length_s,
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
    tokens = number_takes(tokens)
    missing = [lab for lab in labels if not any(t.label == lab for t in tokens)]
    if missing:
        raise StimulusError(
            f"no {'unseen ' if training is not None else ''}token for the labels "
            f"{', '.join(missing)} in {spec.source} source {spec.path}"
            + (f" after excluding the training data ({training.origin})" if training else "")
        )
    return tokens


def number_takes(tokens: Sequence[Token]) -> list[Token]:
    """The tokens with ``take`` = 1, 2, ... per label, in id order (the takes of a label).

    Parameters
    ----------
    tokens : sequence of Token
        The tokens.

    Returns
    -------
    list of Token
        The same tokens sorted by id, numbered.
    """
    from dataclasses import replace

    counts: dict[str, int] = {}
    out = []
    for t in sorted(tokens, key=lambda t: t.id):
        counts[t.label] = counts.get(t.label, 0) + 1
        out.append(replace(t, take=counts[t.label]))
    return out


def count_takes(tokens: Sequence[Token], labels: Sequence[str]) -> dict[str, int]:
    """How many takes each label has.

    Parameters
    ----------
    tokens : sequence of Token
        The tokens.
    labels : sequence of str
        The labels to count.

    Returns
    -------
    dict of str to int
        Label -> number of its tokens.
    """
    return {lab: sum(t.label == lab for t in tokens) for lab in labels}


def select_per_label(
    tokens: Sequence[Token],
    *,
    labels: Sequence[str],
    max_per_label: int,
    seed: int,
    choose: str = "random",
) -> tuple[list[Token], list[Token]]:
    """Keep at most ``max_per_label`` tokens per label: (kept, spare).

    ``choose``: ``"random"`` (seeded), ``"first"`` (the first takes in id order) or ``"snr"``
    (the takes of the highest own SNR, ``Token.snr_db``; ties by id). ``max_per_label = 0``
    keeps every token. Both lists are sorted by token id.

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
    choose : {"random", "first", "snr"}
        How the takes of a label are chosen.

    Returns
    -------
    kept : list of Token
        The chosen tokens.
    spare : list of Token
        The others of those labels.
    """
    if choose not in ("random", "first", "snr"):
        raise StimulusError(f"choose must be 'random', 'first' or 'snr', got {choose!r}")
    if max_per_label <= 0:
        return sorted(tokens, key=lambda t: t.id), []
    rng = np.random.default_rng([seed, 7])
    kept, spare = [], []
    for lab in labels:
        mine = sorted((t for t in tokens if t.label == lab), key=lambda t: t.id)
        order = rng.permutation(len(mine))  # drawn for every choice: the seed stream is stable
        if choose == "first":
            order = np.arange(len(mine))
        elif choose == "snr":
            missing = [t.id for t in mine if t.snr_db is None]
            if missing:
                raise StimulusError(
                    f"choose = 'snr' needs each take's SNR: tokens {missing[:3]} have none "
                    "(it is measured when [tokens] trim is 'energy' or 'vad')"
                )
            order = np.array(
                sorted(range(len(mine)), key=lambda i: (-mine[i].snr_db, mine[i].id)), dtype=int
            )
        chosen = set(order[:max_per_label].tolist())
        kept += [t for i, t in enumerate(mine) if i in chosen]
        spare += [t for i, t in enumerate(mine) if i not in chosen]
    return sorted(kept, key=lambda t: t.id), sorted(spare, key=lambda t: t.id)


# --------------------------------------------------------------------------------------------
# Media
# --------------------------------------------------------------------------------------------


def _segment(token: Token, n_src: int, src_fps: float, fps: float) -> tuple[float, float, int]:
    """(start s, stop s, number of output frames) of a token in its source.

    Untrimmed tokens are cut on source frames (``[start_s, end_s)`` rounded to frames);
    trimmed ones (:attr:`Token.exact`) at their exact times, and may run past the end of the
    video (the audio is padded with silence, the last frame held).
    """
    if token.exact:
        start = max(0.0, token.start_s or 0.0)
        stop = token.end_s if token.end_s is not None else n_src / src_fps
        if stop - start < 1.0 / fps or start >= n_src / src_fps:
            raise StimulusError(
                f"token {token.id}: the segment [{token.start_s}, {token.end_s}) s holds no "
                f"frame of {token.video} ({n_src} frames at {src_fps:g} fps)"
            )
        return start, stop, max(1, round((stop - start) * fps))
    first = 0 if token.start_s is None else max(0, round(token.start_s * src_fps))
    stop = n_src if token.end_s is None else min(n_src, round(token.end_s * src_fps))
    if stop - first < 1:
        raise StimulusError(
            f"token {token.id}: the segment [{token.start_s}, {token.end_s}) s holds no frame "
            f"of {token.video} ({n_src} frames at {src_fps:g} fps)"
        )
    n_out = max(1, round((stop - first) / src_fps * fps))
    return first / src_fps, stop / src_fps, n_out


def _cut_audio(
    mono: np.ndarray,
    src_rate: int,
    start_s: float,
    stop_s: float,
    n_out: int,
    fps: float,
    sample_rate: int,
) -> np.ndarray:
    from scipy.signal import resample_poly

    a0, a1 = round(start_s * src_rate), round(stop_s * src_rate)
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
    start, stop, n_out = _segment(token, info.n_frames, info.fps, fps)
    return _cut_audio(
        audio.mean(axis=1).astype(np.float64), src_rate, start, stop, n_out, fps, sample_rate
    )


def _count_frames(path: Path) -> int:
    """The number of video frames of a file, by demuxing (no decoding)."""
    from avhead.video import _open

    with _open(path) as container:
        stream = container.streams.video[0]
        return sum(1 for packet in container.demux(stream) if packet.size)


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
    from avhead.video import iter_frames, probe, read_audio

    try:
        # only the frames of the token are kept (a 6-s 4K take is 3.7 GB of RGB frames)
        info = probe(token.video)
        src_fps = info.fps
        n_src = _count_frames(token.video)
        audio, src_rate = read_audio(token.video)
    except VideoError as exc:
        raise StimulusError(f"token {token.id}: {exc}") from exc
    start, stop, n_out = _segment(token, n_src, src_fps, fps)
    if token.exact:  # the source frame covering each output frame's start
        idx = np.floor((start + np.arange(n_out) / fps) * src_fps + 1e-6).astype(int)
        idx = np.clip(idx, 0, n_src - 1)
    else:
        first, last = round(start * src_fps), round(stop * src_fps) - 1
        idx = first + np.minimum(
            np.floor(np.arange(n_out) * src_fps / fps + 1e-6).astype(int), last - first
        )
    wanted = set(idx.tolist())
    decoded: dict[int, np.ndarray] = {}
    try:
        for k, (_t, frame) in enumerate(iter_frames(token.video, max_frames=int(idx.max()) + 1)):
            if k in wanted:
                decoded[k] = frame
    except VideoError as exc:
        raise StimulusError(f"token {token.id}: {exc}") from exc
    if not decoded:
        raise StimulusError(f"token {token.id}: {token.video} decoded to no frame")
    last_decoded = max(decoded)
    idx = np.minimum(idx, last_decoded)  # the container announced more frames than it holds
    seg = _cut_audio(
        audio.mean(axis=1).astype(np.float64), src_rate, start, stop, n_out, fps, sample_rate
    )
    return TokenMedia(
        frames=np.stack([decoded[k] if k in decoded else decoded[last_decoded] for k in idx]),
        audio=seg,
        fps=float(fps),
        sample_rate=int(sample_rate),
        source_frames=idx,
        source_fps=float(src_fps),
    )
