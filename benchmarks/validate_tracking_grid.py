"""Real-data validation of the tracker on GRID speaker s1: bilabial closures and lost frames.

For every word that starts with a bilabial closure (/b/ or /p/: the commands "bin", "place",
the colour "blue", the preposition "by", the adverb "please" and the letters "b" and "p"; the
letter "m" is /ɛm/ and starts with a vowel, no digit starts with a bilabial), the mouth opening
at the closure must be smaller than at the word's vowel:

* closure: the smallest opening over the frames k0-1 .. k0+1, k0 the frame holding the word's
  aligned start (the lips close just before the release, which the aligner may place either side);
* vowel: the largest opening over the rest of the word (frames k0+2 .. the word's last frame).

The opening is ``AUV11 + AUV0`` (jaw drop + upper-lip raiser, unit values) and, as a second
measure, the gap between the inner lip midpoints in Candide-3 model units,
``0.26 AUV11 + 0.065 AUV0`` (vertices 40 and 87). A stricter variant compares the single
frame k0 with the word's middle frame. Lost frames are counted over all clips. The units in
each clip's closing silence (mouth at rest) are averaged: their spread across clips measures
drift and per-clip zero offsets. Drift proper: the units of each clip's last frame, tracked
through the clip, minus those of the same frame fitted alone (no history) to the clip's neutral
texture (its person model).

Run (nice'd: the machine is shared)::

    AVHEAD_DATA=../shared/data nice -n 10 python benchmarks/validate_tracking_grid.py
    ... --limit 20 --config texture_width=80 --overlays /tmp/overlays --overlay-clips bbaf2n
    ... --person-from bbaf2n   (one person model, from that clip, for every clip)

Writes benchmarks/results/tracking_grid.json (unless --no-write).
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avhead._atomic import atomic_write_text  # noqa: E402
from avhead.corpus.grid import list_grid_clips  # noqa: E402
from avhead.errors import TrackingError  # noqa: E402
from avhead.tracking import FaceTracker, TrackerConfig, track_video  # noqa: E402

BILABIAL_WORDS = ("bin", "place", "blue", "by", "please", "b", "p")


def _config(pairs: list[str]) -> TrackerConfig:
    kwargs = {}
    for pair in pairs:
        key, _, value = pair.partition("=")
        try:
            kwargs[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            kwargs[key] = value
    return TrackerConfig(**kwargs)


def closure_checks(result, words, fps: float) -> list[dict]:
    """One record per bilabial-initial word of a clip."""
    au11 = result.visual(["AUV11"])[:, 0]
    au0 = result.visual(["AUV0"])[:, 0]
    opening = au11 + au0
    gap = 0.26 * au11 + 0.065 * au0
    n = result.n_frames
    out = []
    for word in words:
        if word.word not in BILABIAL_WORDS:
            continue
        k0 = int(np.floor(word.start * fps + 1e-6))
        k_end = min(int(np.ceil(word.end * fps - 1e-6)) - 1, n - 1)
        closure = list(range(max(k0 - 1, 0), min(k0 + 2, n)))
        vowel = list(range(k0 + 2, k_end + 1))
        if not closure or not vowel:
            continue
        mid = (k0 + k_end + 1) // 2
        out.append(
            {
                "word": word.word,
                "frame": k0,
                "closure": float(opening[closure].min()),
                "vowel": float(opening[vowel].max()),
                "ok": bool(opening[closure].min() < opening[vowel].max()),
                "ok_gap": bool(gap[closure].min() < gap[vowel].max()),
                "ok_strict": bool(opening[min(k0, n - 1)] < opening[mid]),
                "lost": bool(result.lost[closure + vowel].any()),
            }
        )
    return out


def write_overlay(clip, config: TrackerConfig, out_dir: Path, person=None) -> Path:
    from avhead.tracking import draw_overlay
    from avhead.video import VideoWriter, probe, read_audio

    info = probe(clip.video)
    audio, rate = read_audio(clip.video)
    path = out_dir / f"{clip.id}_overlay.mp4"
    scale = 2
    with VideoWriter(
        path,
        fps=info.fps,
        size=(info.width * scale, info.height * scale),
        audio=audio,
        sample_rate=rate,
    ) as writer:
        track_video(
            clip.video,
            config=config,
            person=person,
            on_frame=lambda frame, state: writer.write(draw_overlay(frame, state, scale=scale)),
        )
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--limit", type=int, default=None, help="only the first N clips")
    parser.add_argument("--every", type=int, default=1, help="every k-th clip")
    parser.add_argument("--config", nargs="*", default=[], metavar="KEY=VALUE")
    parser.add_argument("--overlays", type=Path, default=None, help="folder for overlay mp4s")
    parser.add_argument("--overlay-clips", nargs="*", default=[])
    parser.add_argument(
        "--person-from",
        default=None,
        metavar="CLIP_ID",
        help="track this clip first and use its person model for every clip",
    )
    parser.add_argument("--threads", type=int, default=1, help="OpenCV threads (default 1)")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument(
        "--output", type=Path, default=ROOT / "benchmarks" / "results" / "tracking_grid.json"
    )
    args = parser.parse_args(argv)
    cv2.setNumThreads(args.threads)
    config = _config(args.config)
    clips = list_grid_clips()[:: args.every][: args.limit]
    person = None
    if args.person_from:
        ref = {c.id: c for c in list_grid_clips()}[args.person_from]
        person = track_video(ref.video, config=config).person
    records, per_clip = [], []
    t_total = time.perf_counter()
    n_frames = 0
    for i, clip in enumerate(clips):
        t0 = time.perf_counter()
        last = {}
        try:
            result = track_video(
                clip.video,
                config=config,
                person=person,
                on_frame=lambda frame, state, last=last: last.update(frame=frame),
            )
        except TrackingError as exc:
            print(f"{clip.id}: FAILED {exc}", file=sys.stderr)
            per_clip.append({"id": clip.id, "error": str(exc)})
            continue
        dt = time.perf_counter() - t0
        n_frames += result.n_frames
        checks = closure_checks(result, clip.words, result.fps)
        # The closing silence (mouth at rest): the units should return near 0 in every clip.
        rest = result.units[int(np.ceil(clip.words[-1].end * result.fps)) + 2 :]
        # Drift: the last frame tracked through the clip vs fitted on its own to the same
        # neutral texture (the clip's person model), with no history.
        direct = FaceTracker(config).init(last["frame"], person=result.person)
        drift = (result.units[-1] - direct.units).round(4).tolist()
        for c in checks:
            c["clip"] = clip.id
        records += checks
        per_clip.append(
            {
                "id": clip.id,
                "n_frames": result.n_frames,
                "lost": int(result.lost.sum()),
                "seconds": round(dt, 3),
                "median_residual": round(float(np.median(result.residual)), 4),
                "max_residual": round(float(result.residual.max()), 4),
                "bilabial_ok": sum(c["ok"] for c in checks),
                "bilabial_n": len(checks),
                "rest_units": rest.mean(axis=0).round(4).tolist() if len(rest) else None,
                "drift_last_frame": drift,
            }
        )
        if (i + 1) % 10 == 0 or i + 1 == len(clips):
            ok = np.mean([r["ok"] for r in records]) if records else float("nan")
            print(f"[{i + 1}/{len(clips)}] closures ok {ok:.3f} ({len(records)})", flush=True)
    elapsed = time.perf_counter() - t_total
    by_word = defaultdict(list)
    for r in records:
        by_word[r["word"]].append(r)
    rest = np.array([c["rest_units"] for c in per_clip if c.get("rest_units") is not None])
    summary = {
        "clips": len(clips),
        "failed_clips": sum("error" in c for c in per_clip),
        "frames": n_frames,
        "lost_frames": sum(c.get("lost", 0) for c in per_clip),
        "clips_with_lost_frames": sum(c.get("lost", 0) > 0 for c in per_clip),
        "closures": len(records),
        "closure_smaller_than_vowel": float(np.mean([r["ok"] for r in records])),
        "closure_smaller_than_vowel_gap": float(np.mean([r["ok_gap"] for r in records])),
        "closure_smaller_than_vowel_strict": float(np.mean([r["ok_strict"] for r in records])),
        "unit_names": list(config.units),
        "rest_units_mean": rest.mean(axis=0).round(4).tolist(),
        "rest_units_std_across_clips": rest.std(axis=0).round(4).tolist(),
        "drift_last_frame_mean_abs": np.abs(
            [c["drift_last_frame"] for c in per_clip if "drift_last_frame" in c]
        )
        .mean(axis=0)
        .round(4)
        .tolist(),
        "seconds": round(elapsed, 1),
        "frames_per_second": round(n_frames / elapsed, 1),
        "opencv_threads": args.threads,
        "person_from": args.person_from,
    }
    print(f"\n{'word':>8} {'n':>4} {'ok':>6} {'gap':>6} {'strict':>6} {'closure':>8} {'vowel':>7}")
    for word in BILABIAL_WORDS:
        rs = by_word.get(word, [])
        if rs:
            print(
                f"{word:>8} {len(rs):4d} {np.mean([r['ok'] for r in rs]):6.3f} "
                f"{np.mean([r['ok_gap'] for r in rs]):6.3f} "
                f"{np.mean([r['ok_strict'] for r in rs]):6.3f} "
                f"{np.mean([r['closure'] for r in rs]):8.3f} "
                f"{np.mean([r['vowel'] for r in rs]):7.3f}"
            )
    for key, value in summary.items():
        print(f"{key:>36}: {value}")
    if args.overlays is not None:
        args.overlays.mkdir(parents=True, exist_ok=True)
        wanted = set(args.overlay_clips)
        for clip in list_grid_clips():
            if clip.id in wanted:
                print("overlay:", write_overlay(clip, config, args.overlays, person))
    if not args.no_write:
        payload = {
            "summary": summary,
            "config": config.to_dict(),
            "by_word": {
                w: {
                    "n": len(rs),
                    "ok": float(np.mean([r["ok"] for r in rs])),
                    "ok_gap": float(np.mean([r["ok_gap"] for r in rs])),
                    "ok_strict": float(np.mean([r["ok_strict"] for r in rs])),
                    "mean_closure": float(np.mean([r["closure"] for r in rs])),
                    "mean_vowel": float(np.mean([r["vowel"] for r in rs])),
                }
                for w, rs in by_word.items()
            },
            "failures": [r for r in records if not r["ok"]],
            "clips": per_clip,
        }
        atomic_write_text(args.output, json.dumps(payload, indent=1) + "\n")
        print("wrote", args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
