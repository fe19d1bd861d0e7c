#!/usr/bin/env python3
"""Contact sheet of a stimulus set: one row per condition, frames across one token's clip.

    python scripts/stimulus_frames.py STIMULI -o docs/images/stimuli-grid-letters.png
        [--token bbaf2n:f] [--snr -10] [--frames 6]

Reads clips through the manifest (so it shows what participants see), labels each row with the
condition and each column with the frame index; the first and last columns are in the noise
lead and lag.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("stimuli", type=Path)
    parser.add_argument("-o", "--output", type=Path, required=True)
    parser.add_argument("--token", default=None, help="token id (default: the first main one)")
    parser.add_argument("--snr", type=float, default=None)
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--size", type=int, default=144, help="thumbnail size in pixels")
    args = parser.parse_args(argv)

    from PIL import Image, ImageDraw

    from avhead.video import read_video
    from perceptual.stimulus_set import load_stimulus_set

    stim = load_stimulus_set(args.stimuli)
    main_clips = stim.main
    token = args.token or sorted(c.token for c in main_clips)[0]
    snr = args.snr if args.snr is not None else max(c.snr_db for c in main_clips)
    order = ["audio_only", "natural", "synthetic_audio", "synthetic_true"]
    rows = sorted(
        (c for c in main_clips if c.token == token and c.snr_db == snr),
        key=lambda c: order.index(c.condition),
    )
    if not rows:
        raise SystemExit(f"no clip of token {token} at {snr} dB")
    first = rows[0]
    lead, tok = first.extra.get("lead_frames", 0), first.extra.get("token_frames", 1)
    picks = np.unique(
        np.r_[
            max(lead - 2, 0),
            lead + np.linspace(0, tok - 1, args.frames - 2).round(),
            lead + tok + 1,
        ].astype(int)
    )
    s, pad, label_w, head_h = args.size, 4, 118, 18
    sheet = Image.new(
        "RGB",
        (label_w + len(picks) * (s + pad), head_h + len(rows) * (s + pad)),
        (255, 255, 255),
    )
    draw = ImageDraw.Draw(sheet)
    for j, k in enumerate(picks):
        where = "lead" if k < lead else ("lag" if k >= lead + tok else "token")
        draw.text((label_w + j * (s + pad) + 4, 3), f"frame {k} ({where})", fill=(0, 0, 0))
    for i, clip in enumerate(rows):
        frames, _, _ = read_video(clip.path)
        y = head_h + i * (s + pad)
        draw.text((4, y + s // 2 - 6), clip.condition, fill=(0, 0, 0))
        for j, k in enumerate(picks):
            img = Image.fromarray(frames[min(k, len(frames) - 1)]).resize((s, s), Image.LANCZOS)
            sheet.paste(img, (label_w + j * (s + pad), y))
    title = f"token {token} ({first.label}), {snr:g} dB SNR"
    draw.text((4, 3), title[:18], fill=(0, 0, 0))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(args.output, optimize=True)
    print(f"{args.output}: {title}, frames {[int(k) for k in picks]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
