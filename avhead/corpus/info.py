"""What a corpus holds: counts and durations per split, lost frames, visual parameter ranges."""

from __future__ import annotations

from typing import Any

import numpy as np

from avhead.corpus.format import Corpus

__all__ = ["corpus_info", "format_info"]

_QUANTILES = (("min", 0.0), ("p01", 0.01), ("median", 0.5), ("p99", 0.99), ("max", 1.0))


def _totals(n_utt: int, frames: int, lost: int, fps: float) -> dict[str, Any]:
    return {
        "utterances": n_utt,
        "frames": frames,
        "duration_s": frames / fps,
        "lost_frames": lost,
        "lost_fraction": lost / frames if frames else 0.0,
    }


def corpus_info(corpus: Corpus) -> dict[str, Any]:
    """Summary statistics of ``corpus`` (reads every visual file once).

    Parameters
    ----------
    corpus : Corpus
        The opened corpus.

    Returns
    -------
    dict
        JSON-ready: ``splits`` (per split: utterances, frames, duration_s, lost_frames,
        lost_fraction), ``total`` (the same over all utterances), ``visual`` (per visual
        parameter: min, p01, median, p99, max, mean, std over the frames of every utterance
        outside the ``excluded`` split), ``with_words``/``with_text`` (utterances with aligned
        words / a transcript), ``failed`` (clips the build skipped), and the manifest's
        ``split`` and ``source`` descriptions.

    Raises
    ------
    CorpusError
        If a visual file cannot be read.
    """
    per_split: dict[str, list[int]] = {}
    visual_rows = []
    total_frames = total_lost = 0
    for utt in corpus.utterances:
        track = utt.load_visual()
        n_lost = int(np.count_nonzero(track.lost)) if track.lost is not None else 0
        counts = per_split.setdefault(utt.split, [0, 0, 0])
        counts[0] += 1
        counts[1] += utt.n_frames
        counts[2] += n_lost
        total_frames += utt.n_frames
        total_lost += n_lost
        if utt.split != "excluded":
            visual_rows.append(track.visual)
    visual: dict[str, dict[str, float]] = {}
    if visual_rows:
        values = np.concatenate(visual_rows)
        for j, name in enumerate(corpus.visual_names):
            column = values[:, j]
            stats = {key: float(np.quantile(column, q)) for key, q in _QUANTILES}
            stats["mean"] = float(column.mean())
            stats["std"] = float(column.std())
            visual[name] = stats
    meta = corpus.meta
    return {
        "root": str(corpus.root),
        "fps": corpus.fps,
        "visual_names": list(corpus.visual_names),
        "splits": {
            name: _totals(n, f, lost, corpus.fps)
            for name, (n, f, lost) in sorted(per_split.items())
        },
        "total": _totals(len(corpus), total_frames, total_lost, corpus.fps),
        "visual": visual,
        "with_words": sum(1 for u in corpus.utterances if u.words),
        "with_text": sum(1 for u in corpus.utterances if u.words or u.info.get("text")),
        "failed": [f.get("id") for f in meta.get("failed", []) if isinstance(f, dict)],
        "split": meta.get("split", {}),
        "source": meta.get("source", {}),
    }


def format_info(info: dict[str, Any]) -> str:
    """A readable multi-line report of :func:`corpus_info`.

    Parameters
    ----------
    info : dict
        The output of :func:`corpus_info`.

    Returns
    -------
    str
        The report.
    """
    lines = [
        f"corpus {info['root']}: {info['fps']:g} fps, visual {', '.join(info['visual_names'])}"
    ]
    source = info.get("source") or {}
    if source.get("kind"):
        lines.append(f"  built from {source.get('kind')} {source.get('input', '')}".rstrip())
    split = info.get("split") or {}
    if split.get("method") in ("hash", "rank"):
        how = "smallest id hashes" if split["method"] == "rank" else "id hash below the fraction"
        lines.append(
            f"  split: {how}, seed {split.get('seed')}, test fraction "
            f"{split.get('test_fraction')}; lost-frame fraction > {split.get('max_lost')} "
            "-> excluded"
        )
    elif split.get("method") == "list":
        lines.append(
            f"  split: test list {split.get('test_list')} "
            f"({len(split.get('test_ids', []))} ids); lost-frame fraction > "
            f"{split.get('max_lost')} -> excluded"
        )
    header = f"  {'split':<10} {'utts':>6} {'frames':>8} {'minutes':>8} {'lost %':>7}"
    lines.append(header)
    rows = [*info["splits"].items(), ("total", info["total"])]
    for name, t in rows:
        lines.append(
            f"  {name:<10} {t['utterances']:>6} {t['frames']:>8} {t['duration_s'] / 60:>8.2f} "
            f"{100 * t['lost_fraction']:>7.2f}"
        )
    lines.append(
        f"  transcripts: {info['with_words']} with aligned words, {info['with_text']} with text"
    )
    if info["failed"]:
        shown = ", ".join(str(i) for i in info["failed"][:5])
        lines.append(
            f"  failed clips (skipped): {len(info['failed'])}: {shown}"
            f"{' ...' if len(info['failed']) > 5 else ''}"
        )
    if info["visual"]:
        lines.append("  visual parameters (frames outside 'excluded'):")
        lines.append(
            f"    {'name':<8} {'min':>8} {'p01':>8} {'median':>8} {'p99':>8} {'max':>8} "
            f"{'mean':>8} {'std':>8}"
        )
        for name, s in info["visual"].items():
            lines.append(
                f"    {name:<8} "
                + " ".join(
                    f"{s[k]:>8.3f}" for k in ("min", "p01", "median", "p99", "max", "mean", "std")
                )
            )
    return "\n".join(lines)
