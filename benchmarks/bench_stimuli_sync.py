#!/usr/bin/env python3
"""Do the synthetic-from-true clips move in step with the natural video? Lag table + JSON.

    AVHEAD_DATA=../shared/data python benchmarks/bench_stimuli_sync.py STIMULI [--json OUT]

For every token of a built stimulus set with a ``synthetic_true`` condition: the *tracked* mouth
opening is AUV11 + 0.3 AUV0 (jaw drop plus upper-lip raiser, weighted by how far each moves the
lips in Candide-3: about 0.23 and 0.07 model units per unit value) of the frames the natural clip
shows, taken from the protocol's corpus (or the tracker); the *rendered* mouth opening is the
fraction of dark mouth-interior pixels in the decoded ``synthetic_true`` clip
(:func:`perceptual.sync.mouth_opening`, against the still head), over the whole clip (the noise
lead and lag hold the token's first and last values in both). The lag is the shift between
the two with the highest correlation, within ±3 frames; positive = the rendered mouth is late.
A cruder, independent view is recorded too: the lag between dark pixels around the natural
clip's mouth and the rendered opening.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np

from avhead.data import portable_path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "bench_stimuli_sync.json"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("stimuli", type=Path)
    parser.add_argument("--snr", type=float, default=None, help="which SNR's clips (any)")
    parser.add_argument("--json", type=Path, default=OUT)
    args = parser.parse_args(argv)

    from avhead.video import read_video
    from perceptual import _synthesis
    from perceptual.stimuli import TokenContext, TokenPlan
    from perceptual.stimulus_set import load_stimulus_set
    from perceptual.sync import best_lag, mouth_opening
    from perceptual.tokens import Token, load_token_media

    stim = load_stimulus_set(args.stimuli)
    protocol = stim.protocol()
    clips = [c for c in stim.main if c.condition == "synthetic_true"]
    if not clips:
        raise SystemExit(f"{args.stimuli} has no synthetic_true clips")
    snr = args.snr if args.snr is not None else clips[0].snr_db
    clips = sorted((c for c in clips if c.snr_db == snr), key=lambda c: c.token)
    out = protocol.output
    still = None
    rows = []
    for clip in clips:
        e = clip.extra
        video = protocol.resolve_path(protocol.tokens.path)
        if protocol.tokens.source == "grid":
            video = video / protocol.tokens.speaker / "video" / e["source"]
        else:
            video = video / e["source"]
        token = Token(
            clip.token,
            clip.label,
            video,
            clip.token.split(":")[0],
            start_s=e.get("source_start_s"),
            end_s=e.get("source_end_s"),
        )
        media = load_token_media(token, fps=out.fps, sample_rate=out.sample_rate)
        plan = TokenPlan(token, e["lead_frames"], e["token_frames"], e["lag_frames"])
        ctx = TokenContext(protocol=protocol, plan=plan, media=media, head=stim.head)
        names = _synthesis.visual_names(ctx)
        params = _synthesis.tracked_parameters(ctx)
        tracked = params[:, names.index("AUV11")] + 0.3 * params[:, names.index("AUV0")]
        if still is None:
            still = _synthesis.still_head_frame(ctx)
        frames, _, _ = read_video(clip.path)
        # the whole clip: the noise lead and lag hold the first and last frame in both
        lead, lag_frames = e["lead_frames"], e["lag_frames"]
        tracked = np.r_[np.repeat(tracked[0], lead), tracked, np.repeat(tracked[-1], lag_frames)]
        rendered = mouth_opening(frames, still=still)
        n = min(tracked.size, rendered.size)
        tracked, rendered = tracked[:n], rendered[:n]
        if np.std(tracked) < 1e-6 or np.std(rendered) < 1e-6:
            continue
        lag, r = best_lag(tracked, rendered, max_lag=3)
        r0 = float(np.corrcoef(tracked, rendered)[0, 1])
        row = {"token": clip.token, "frames": n, "lag": lag, "r_at_lag": r, "r_at_0": r0}
        # a cruder, independent view: dark pixels around the natural clip's mouth (the face
        # crop's lower middle; lips, beard and lighting make it noisy)
        natural = next(
            (
                c
                for c in stim.main
                if c.token == clip.token and c.snr_db == snr and c.condition == "natural"
            ),
            None,
        )
        if natural is not None:
            nat, _, _ = read_video(natural.path)
            seen = mouth_opening(nat, still=nat[0], region=(0.6, 0.85, 0.35, 0.65), darkness=0.6)
            if np.std(seen[:n]) > 0:
                row["natural_pixels_lag"], row["natural_pixels_r"] = best_lag(
                    seen[:n], rendered, max_lag=3
                )
        rows.append(row)
    lags = Counter(r["lag"] for r in rows)
    record = {
        "stimuli": portable_path(args.stimuli, base=ROOT),
        "snr_db": snr,
        "tokens": len(rows),
        "lag_histogram": {str(k): v for k, v in sorted(lags.items())},
        "fraction_lag_within_1_frame": sum(abs(r["lag"]) <= 1 for r in rows) / len(rows),
        "median_abs_lag": float(np.median([abs(r["lag"]) for r in rows])),
        "median_r_at_0": float(np.median([r["r_at_0"] for r in rows])),
        "natural_pixels_lag_histogram": {
            str(k): v
            for k, v in sorted(
                Counter(r["natural_pixels_lag"] for r in rows if "natural_pixels_lag" in r).items()
            )
        },
        "per_token": rows,
    }
    print(f"{'token':<14}{'frames':>7}{'lag':>5}{'r(lag)':>8}{'r(0)':>7}")
    for r in rows:
        print(
            f"{r['token']:<14}{r['frames']:>7}{r['lag']:>5}{r['r_at_lag']:>8.3f}{r['r_at_0']:>7.3f}"
        )
    print(
        f"lags: {dict(sorted(lags.items()))}; within 1 frame: "
        f"{record['fraction_lag_within_1_frame']:.0%}; median r at 0: {record['median_r_at_0']:.3f}"
    )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
