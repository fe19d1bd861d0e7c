#!/usr/bin/env python3
"""The figures of docs/heads.md, made from the reference data.

    AVHEAD_DATA=../shared/data nice -n 10 python benchmarks/head_figures.py [--out docs/images]

* ``talk_<head>_open.png`` / ``talk_<head>_closed.png``: GRID s1 ``pbai4n`` ("place blue at i
  four now") tracked with ``avhead.tracking``; the tracked mouth units drive each head; frame 30
  ("i", open) and frame 21 (the /b/ of "blue", closed), 640x480, 4x anti-aliasing;
* ``talk_sheet.png``: six frames of that clip for both heads (/p/, vowel, /b/, open, /f/, open);
* ``regions.png``: which rule drives each vertex (white: interpolated in a Candide-3 triangle,
  red: faded from the face, blue: still, green: other parts);
* ``jaw_open.png``: ICT-FaceKit's artist-made ``jawOpen`` next to the retargeted AUV11 scaled by
  its best fit, front and side;
* ``fit_tool.png``: the ``avhead fit`` window on Lee Perry-Smith (offscreen Qt).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

HEADS = ("lee-perry-smith", "ict-facekit")
SHEET = {
    13: "/p/ of 'place'",
    18: "'place' vowel",
    21: "/b/ of 'blue'",
    30: "'i' (open)",
    37: "/f/ of 'four'",
    42: "'now' (open)",
}


def _label(image: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.fromarray(image)
    draw = ImageDraw.Draw(im)
    draw.rectangle([0, 0, im.width, 14], fill=(0, 0, 0))
    draw.text((3, 1), text, fill=(255, 255, 255))
    return np.asarray(im)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/images"))
    args = parser.parse_args(argv)
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PIL import Image

    from avhead.data import data_path
    from avhead.face.animation import TalkingHead, get_rig
    from avhead.face.render import Camera, HeadRenderer, face_camera
    from avhead.retarget.compare import jaw_open_fit
    from avhead.tracking import track_video

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    clip = data_path("grid/s1/video/pbai4n.mpg")
    track = track_video(clip)
    names = ("AUV0", "AUV11", "AUV2", "AUV14")
    params = track.visual(list(names))
    rows = []
    for head in HEADS:
        rig = get_rig(head)
        with TalkingHead(rig, size=(640, 480), antialias=4, names=names) as th:
            frames = {k: next(th.frames(params[k : k + 1], names=names)) for k in SHEET}
        Image.fromarray(frames[30]).save(out / f"talk_{head}_open.png", optimize=True)
        Image.fromarray(frames[21]).save(out / f"talk_{head}_closed.png", optimize=True)
        tiles = []
        for k, text in SHEET.items():
            crop = frames[k][150:400, 180:460]
            tiles.append(
                _label(np.asarray(Image.fromarray(crop).resize((210, 188))), f"{k}: {text}")
            )
        rows.append(np.hstack(tiles))
    Image.fromarray(np.vstack(rows)).save(out / "talk_sheet.png", optimize=True)

    # regions
    colours = np.array([[0.35, 0.45, 1, 1], [1, 1, 1, 1], [1, 0.35, 0.35, 1], [0.35, 1, 0.35, 1]])
    tiles = []
    for head in HEADS:
        rig = get_rig(head)
        cam = face_camera(rig.calibration, rig.candide, aspect=4 / 3, fill=0.6)
        with HeadRenderer(
            rig.head,
            size=(400, 300),
            camera=cam,
            antialias=4,
            vertex_colors=colours[rig.region[rig.head.weld]],
            skin_color=(0.92, 0.92, 0.92),
        ) as r:
            tiles.append(_label(r.render(), head))
    Image.fromarray(np.hstack(tiles)).save(out / "regions.png", optimize=True)

    # jawOpen against the retargeted jaw drop
    rig = get_rig("ict-facekit")
    deltas = data_path("heads/ict-facekit/ict_blendshape_deltas.npz")
    fit = jaw_open_fit(rig, deltas)
    with np.load(deltas) as data:
        names_all = [str(n) for n in data["expression_names"]]
        jaw = np.asarray(data["expression_deltas"][names_all.index("jawOpen")], dtype=float)
    from scipy.spatial import cKDTree

    with np.load(deltas) as data:
        _, welded = cKDTree(rig.head.welded_vertices).query(np.asarray(data["neutral"], float))
    artist = np.zeros((rig.head.n_welded, 3))
    artist[welded] = jaw
    artist = rig.rest + artist[rig.head.weld]
    ours = rig.rest + rig.displacement(np.array([fit["scale"]]), ["AUV11"])
    rot = rig.calibration.pose.matrix
    target = rig.candide_rest[87] - 0.1 * np.ptp(rig.candide_rest[:, 1]) * rot[:, 1]
    dist = 2.2 * np.ptp(rig.candide_rest[:, 1])
    from avhead.face.animation import SKIN_TONE
    from avhead.face.shading import mouth_shading

    tiles = []
    for view in (rot[:, 2], 0.6 * rot[:, 0] + 0.8 * rot[:, 2]):
        cam = Camera(eye=tuple(target + dist * view), target=tuple(target), up=tuple(rot[:, 1]))
        with HeadRenderer(
            rig.head,
            size=(320, 260),
            camera=cam,
            antialias=4,
            vertex_colors=mouth_shading(rig),
            skin_color=SKIN_TONE,
        ) as r:
            tiles.append(_label(r.render(artist), "artist jawOpen"))
            tiles.append(_label(r.render(ours), f"retargeted AUV11 x {fit['scale']:.2f}"))
    Image.fromarray(np.hstack(tiles)).save(out / "jaw_open.png", optimize=True)
    print(f"jawOpen fit: {fit}")

    # the calibration tool
    from avhead.cli import main as cli

    cal = out / ".lps.calibration.json"
    from avhead.face.calibration import save_calibration

    save_calibration(get_rig("lee-perry-smith").calibration, cal)
    cli(
        [
            "fit",
            "lee-perry-smith",
            "--calibration",
            str(cal),
            "-o",
            str(cal),
            "--screenshot",
            str(out / "fit_tool.png"),
        ]
    )
    cal.unlink()
    for f in sorted(out.glob("*.png")):
        print(f"{f}: {f.stat().st_size // 1024} KB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
