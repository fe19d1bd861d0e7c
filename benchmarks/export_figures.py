#!/usr/bin/env python3
"""The exports of docs/export.md from a speech file, and three.js screenshots of the glbs.

    AVHEAD_DATA=../shared/data nice -n 10 python benchmarks/export_figures.py --model M.avhmm

1. One command, ``avhead animate pbai4n.mpg --model M --head lee-perry-smith -o talk.mp4
   --export`` (GRID s1 "place blue at i four now"), writes talk.mp4, talk_arkit.csv,
   talk_arkit.json, talk.glb and talk.wav (timed);
2. ICT-FaceKit written as a glb with its ARKit expression deltas as morph targets, animated
   through them: ``avhead animate ... --head ict-facekit-arkit.glb --drive blendshapes
   --export``;
3. each exported glb opened in three.js (headless Chromium) at the most closed and the most open
   frame of the speech (ARKit jawOpen + mouthLowerDown weights, frames in the middle 80 %) ->
   ``docs/images/threejs_<head>_{closed,open}.png``, next to the mp4's frames at the same times
   -> ``docs/images/export_<head>.png``; what three.js read goes to
   ``benchmarks/results/export_figures.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT_JSON = ROOT / "benchmarks" / "results" / "export_figures.json"
SIZE = (320, 240)


def _openness(doc: dict) -> np.ndarray:
    names = doc["names"]
    w = np.asarray(doc["weights"])
    low = 0.5 * (w[:, names.index("mouthLowerDownLeft")] + w[:, names.index("mouthLowerDownRight")])
    return w[:, names.index("jawOpen")] + low


def _mp4_frames(path: Path, indices) -> list[np.ndarray]:
    import av

    want = {int(i) for i in indices}
    out = {}
    with av.open(str(path)) as container:
        for k, frame in enumerate(container.decode(video=0)):
            if k in want:
                out[k] = frame.to_ndarray(format="rgb24")
    return [out[int(i)] for i in indices]


def _sheet(rows, labels, path: Path) -> None:
    from PIL import Image, ImageDraw

    w, h = SIZE
    im = Image.new("RGB", (2 * w, len(rows) * h), (255, 255, 255))
    draw = ImageDraw.Draw(im)
    for r, (a, b) in enumerate(rows):
        for c, img in enumerate((a, b)):
            tile = Image.fromarray(np.ascontiguousarray(img[:, :, :3])).resize((w, h), 1)
            im.paste(tile, (c * w, r * h))
            draw.text((c * w + 6, r * h + 4), labels[r][c], fill=(255, 255, 255))
    im.save(path, optimize=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", required=True, type=Path, help="speech-to-visual model")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    parser.add_argument("--work", type=Path, default=ROOT / ".cache" / "export-figures")
    parser.add_argument("--json", type=Path, default=OUT_JSON)
    args = parser.parse_args(argv)
    from PIL import Image

    from avhead.cli import main as avhead
    from avhead.data import data_path
    from avhead.export.gltf import write_glb
    from avhead.export.livelink import read_weights_json
    from avhead.export.threejs import view_glb
    from avhead.face.head import load_head
    from avhead.retarget.arkit import ict_blendshapes

    speech = data_path("grid/s1/video/pbai4n.mpg")
    args.work.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    result = {
        "benchmark": "export_figures",
        "speech": "grid/s1/video/pbai4n.mpg",
        "model": args.model.name,
        "cpu_count": os.cpu_count(),
        "load_average_start": list(os.getloadavg()),
        "heads": {},
    }
    ict = load_head("ict-facekit")
    ict_glb = args.work / "ict-facekit-arkit.glb"
    write_glb(ict_glb, ict, blendshapes=ict_blendshapes(ict))
    runs = {
        "lps": ("lee-perry-smith", "retarget", "talk"),
        "ict": (str(ict_glb), "blendshapes", "ict_talk"),
    }
    for key, (head, drive, stem) in runs.items():
        mp4 = args.work / f"{stem}.mp4"
        argv_cli = ["animate", str(speech), "--model", str(args.model), "--head", head,
                    "--drive", drive, "--size", "640x480", "-o", str(mp4), "--export"]  # fmt: skip
        t0 = time.perf_counter()
        code = avhead(argv_cli)
        seconds = time.perf_counter() - t0
        if code:
            raise SystemExit(f"avhead animate failed ({code})")
        doc = read_weights_json(mp4.with_name(f"{stem}_arkit.json"))
        openness = _openness(doc)
        n = len(openness)
        lo, hi = int(0.1 * n), int(0.9 * n)
        closed = lo + int(np.argmin(openness[lo:hi]))
        opened = lo + int(np.argmax(openness[lo:hi]))
        fps = float(doc["fps"])
        shots = [args.out / f"threejs_{key}_closed.png", args.out / f"threejs_{key}_open.png"]
        seen = view_glb(mp4.with_suffix(".glb"), [closed / fps, opened / fps],
                        screenshots=shots, size=SIZE)  # fmt: skip
        frames = _mp4_frames(mp4, [closed, opened])
        three = [np.asarray(Image.open(p).convert("RGB")) for p in shots]
        _sheet(
            [(frames[0], three[0]), (frames[1], three[1])],
            [[f"mp4 frame {closed} (closed)", f"three.js t={closed / fps:.2f} s"],
             [f"mp4 frame {opened} (open)", f"three.js t={opened / fps:.2f} s"]],
            args.out / f"export_{key}.png",
        )  # fmt: skip
        files = {p.name: p.stat().st_size for p in sorted(args.work.glob(f"{stem}*"))}
        result["heads"][key] = {
            "head": Path(head).name,
            "drive": drive,
            "command": "avhead " + " ".join(Path(a).name if os.sep in a else a for a in argv_cli),
            "seconds": round(seconds, 2),
            "files_bytes": files,
            "frames": n,
            "closed_frame": closed,
            "open_frame": opened,
            "openness": [round(float(openness[closed]), 3), round(float(openness[opened]), 3)],
            "threejs": seen,
        }
        print(f"{key}: {seconds:.1f} s, frames {closed} (closed) / {opened} (open); {files}")
    result["load_average_end"] = list(os.getloadavg())
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
