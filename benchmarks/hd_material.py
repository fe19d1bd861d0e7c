"""HD test material made from GRID clips: upscaled, padded to 16:9, optionally padded in time.

A lab's camera gives 1920x1080 or 3840x2160 H.264 at 25-60 fps with the speech inside a clip of
several seconds. This script makes such clips from GRID s1 (360x288, 25 fps, 3 s) into a folder
of your choice (never into the repository):

- the frames are scaled by ``height / 288`` (bicubic) and centred on a 16:9 canvas whose sides
  repeat the clip's edge pixels (a plain border would give the face detector an easy time);
- with ``--pad-s S`` the clip is padded in time with S seconds of the first frame and silence
  before, and S seconds of the last frame and silence after (a take with the speech in the middle);
- encoded as H.264 (libx264, crf 18, veryfast, yuv420p) with AAC audio at the clip's rate.

    AVHEAD_DATA=../shared/data python benchmarks/hd_material.py --height 1080 --clips 4 \
        --output /tmp/hd1080 [--pad-s 1.5]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avhead.video import read_audio, read_video, write_video  # noqa: E402


def hd_frames(frames: np.ndarray, *, height: int) -> np.ndarray:
    """Scale ``frames`` (n, h, w, 3) to ``height`` rows and pad them (edge pixels) to 16:9."""
    n, h, w, _ = frames.shape
    factor = height / h
    width_scaled = round(w * factor / 2) * 2
    width = round(height * 16 / 9 / 2) * 2
    left = (width - width_scaled) // 2
    out = np.empty((n, height, width, 3), np.uint8)
    for i, frame in enumerate(frames):
        big = cv2.resize(frame, (width_scaled, height), interpolation=cv2.INTER_CUBIC)
        out[i] = cv2.copyMakeBorder(
            big, 0, 0, left, width - width_scaled - left, cv2.BORDER_REPLICATE
        )
    return out


def make_hd_clip(
    source: Path, output: Path, *, height: int, pad_s: float = 0.0, fps: float | None = None
) -> Path:
    """Write the HD version of GRID clip ``source`` to ``output`` (an .mp4)."""
    frames, _times, src_fps = read_video(source)
    audio, rate = read_audio(source)
    mono = audio.mean(axis=1)
    n_pad = round(pad_s * src_fps)
    if n_pad:
        frames = np.concatenate(
            [np.repeat(frames[:1], n_pad, 0), frames, np.repeat(frames[-1:], n_pad, 0)]
        )
        silence = np.zeros(round(n_pad / src_fps * rate), np.float32)
        mono = np.concatenate([silence, mono, silence])
    mono = mono[: round(frames.shape[0] / src_fps * rate)]
    big = hd_frames(frames, height=height)
    write_video(output, big, fps=fps or src_fps, audio=mono, sample_rate=rate)
    return output


def main(argv=None) -> int:
    from avhead.corpus.grid import list_grid_clips

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--height", type=int, default=1080, help="1080 or 2160")
    parser.add_argument("--clips", type=int, default=4, help="GRID s1 clips, spread out")
    parser.add_argument("--ids", nargs="*", default=None, help="these GRID s1 ids instead")
    parser.add_argument("--pad-s", type=float, default=0.0, help="seconds of stillness around")
    parser.add_argument("--output", type=Path, required=True, help="folder (made if needed)")
    args = parser.parse_args(argv)
    clips = list_grid_clips()
    if args.ids:
        clips = [c for c in clips if c.id in set(args.ids)]
    else:
        clips = clips[:: max(len(clips) // args.clips, 1)][: args.clips]
    args.output.mkdir(parents=True, exist_ok=True)
    for clip in clips:
        out = make_hd_clip(
            clip.video, args.output / f"{clip.id}.mp4", height=args.height, pad_s=args.pad_s
        )
        print("wrote", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
