"""Exports: the Live Link Face CSV and JSON, the animated glb (pygltflib, trimesh, frame k =
rendered frame k), a head with ARKit morph targets driven through them, the CLI, and three.js."""

import csv
import json
import re
import shutil

import numpy as np
import pytest

from avhead.errors import ConfigError, HeadError
from avhead.export.livelink import (
    LIVE_LINK_FACE_COLUMNS,
    full_weights,
    read_live_link_csv,
    read_weights_json,
    timecode,
    write_live_link_csv,
    write_weights_json,
)
from avhead.face.head import load_head
from avhead.retarget.arkit import ARKIT_NAMES, Blendshapes

#: Live Link Face's header, as its recordings (and the tools that read them) have it.
LIVE_LINK_HEADER = (
    "Timecode,BlendShapeCount,EyeBlinkLeft,EyeLookDownLeft,EyeLookInLeft,EyeLookOutLeft,"
    "EyeLookUpLeft,EyeSquintLeft,EyeWideLeft,EyeBlinkRight,EyeLookDownRight,EyeLookInRight,"
    "EyeLookOutRight,EyeLookUpRight,EyeSquintRight,EyeWideRight,JawForward,JawRight,JawLeft,"
    "JawOpen,MouthClose,MouthFunnel,MouthPucker,MouthRight,MouthLeft,MouthSmileLeft,"
    "MouthSmileRight,MouthFrownLeft,MouthFrownRight,MouthDimpleLeft,MouthDimpleRight,"
    "MouthStretchLeft,MouthStretchRight,MouthRollLower,MouthRollUpper,MouthShrugLower,"
    "MouthShrugUpper,MouthPressLeft,MouthPressRight,MouthLowerDownLeft,MouthLowerDownRight,"
    "MouthUpperUpLeft,MouthUpperUpRight,BrowDownLeft,BrowDownRight,BrowInnerUp,BrowOuterUpLeft,"
    "BrowOuterUpRight,CheekPuff,CheekSquintLeft,CheekSquintRight,NoseSneerLeft,NoseSneerRight,"
    "TongueOut,HeadYaw,HeadPitch,HeadRoll,LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,"
    "RightEyePitch,RightEyeRoll"
)
FPS = 25.0
pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def candide(data_dir):
    from avhead.candide import load_candide

    return load_candide(data_dir / "candide3/candide3.wfm")


@pytest.fixture(scope="module")
def rig(tmp_path_factory, candide):
    from avhead.retarget import build_rig
    from tests.avhead._synthetic_heads import synthetic_head, true_calibration

    head = load_head(synthetic_head(tmp_path_factory.mktemp("export"), candide))
    return build_rig(head, true_calibration(head), candide=candide)


def _params(n=12):
    p = np.zeros((n, 4))
    p[:, 1] = 0.6 * np.sin(np.linspace(0, np.pi, n))  # closed at 0, open in the middle
    p[:, 2] = 0.3 * np.cos(np.linspace(0, np.pi, n))  # positive then negative
    return p


# ------------------------------------------------------------------------ CSV and JSON


def test_live_link_csv_has_the_documented_header(tmp_path, rng):
    assert ",".join(LIVE_LINK_FACE_COLUMNS) == LIVE_LINK_HEADER
    weights = rng.uniform(0, 1, (30, 52))
    rotation = rng.normal(0, 0.1, (30, 3))
    path = write_live_link_csv(tmp_path / "t.csv", weights, fps=FPS, head_rotation=rotation)
    rows = list(csv.reader(path.read_text().splitlines()))
    assert ",".join(rows[0]) == LIVE_LINK_HEADER and len(rows) == 31
    assert all(r[1] == "61" for r in rows[1:])  # the value columns after BlendShapeCount
    assert rows[1][0] == "00:00:00:00.000" and rows[27][0] == "00:00:01:01.000"
    back = read_live_link_csv(path)
    np.testing.assert_allclose(back["weights"], weights, atol=1e-6)
    np.testing.assert_allclose(back["head_rotation"], rotation, atol=1e-6)
    assert timecode(3600 * 25 + 61 * 25 + 7, 25) == "01:01:01:07.000"
    assert timecode(1, 30) == "00:00:00:01.000"


def test_csv_and_json_bad_input(tmp_path):
    with pytest.raises(ConfigError, match=r"shape \(n_frames, 52\)"):
        write_live_link_csv(tmp_path / "a.csv", np.zeros((3, 4)), fps=FPS)
    with pytest.raises(ConfigError, match="fps must be"):
        write_live_link_csv(tmp_path / "a.csv", np.zeros((3, 52)), fps=0)
    with pytest.raises(ConfigError, match="head angles"):
        write_live_link_csv(tmp_path / "a.csv", np.zeros((3, 52)), fps=FPS, head_rotation=[1])
    assert not (tmp_path / "a.csv").exists()
    bad = tmp_path / "bad.csv"
    bad.write_text("time,JawOpen\n0,1\n")
    with pytest.raises(ConfigError, match="start with Timecode,BlendShapeCount"):
        read_live_link_csv(bad)
    bad.write_text("Timecode,BlendShapeCount,JawOpen\n0,1,1\n")
    with pytest.raises(ConfigError, match="lacks EyeBlinkLeft"):
        read_live_link_csv(bad)
    with pytest.raises(ConfigError, match="not ARKit blendshape names: jaw"):
        full_weights(np.zeros((2, 1)), ["jaw"])
    (tmp_path / "w.json").write_text('{"format": "other"}')
    with pytest.raises(ConfigError, match="expected format 'avhead-arkit-weights'"):
        read_weights_json(tmp_path / "w.json")


def test_weights_json_round_trip(tmp_path):
    w = full_weights(np.array([[0.2, 0.9], [0.0, 1.0]]), ["jawOpen", "mouthFrownLeft"])
    path = write_weights_json(tmp_path / "w.json", w, fps=30, report={"shapes": ["jawOpen"]})
    doc = read_weights_json(path)
    assert doc["names"] == list(ARKIT_NAMES) and doc["fps"] == 30
    np.testing.assert_allclose(doc["weights"], w)
    assert doc["weights"][0, ARKIT_NAMES.index("jawOpen")] == 0.2


# ----------------------------------------------------------------------------- glb


def test_glb_round_trip_reproduces_the_rendered_vertices(rig, tmp_path):
    """Frame k of the glb (pygltflib, sampled at k / fps) is the vertex set TalkingHead renders
    at frame k: rest + operator @ (basis @ params[k]); bound 1e-5 of the head's size (float32)."""
    import pygltflib
    import trimesh

    from avhead.export.gltf import evaluate_glb, read_glb
    from avhead.export.talk import export_animation
    from avhead.face.render import HIDDEN_PARTS

    params = _params()
    audio = 0.1 * np.sin(np.arange(8000) / 5.0)
    written = export_animation(
        tmp_path / "talk.mp4",
        params=params,
        names=("AUV0", "AUV11", "AUV2", "AUV14"),
        rig=rig,
        fps=FPS,
        audio=audio,
        sample_rate=16000,
    )
    assert {p.name for p in written.values()} == {
        "talk_arkit.csv",
        "talk_arkit.json",
        "talk.glb",
        "talk.wav",
    }
    gltf = pygltflib.GLTF2().load(str(written["glb"]))
    face = next(m for m in gltf.meshes if m.name == "Face")
    assert face.extras["targetNames"] == ["AUV0", "AUV11", "AUV2", "AUV2_neg", "AUV14"]
    assert len(face.primitives[0].targets) == 5
    (anim,) = gltf.animations
    assert {c.target.path for c in anim.channels} == {"weights"}
    times = gltf.accessors[anim.samplers[0].input]
    assert times.count == len(params) and times.max[0] == pytest.approx((len(params) - 1) / FPS)
    assert gltf.cameras and gltf.cameras[0].perspective.yfov > 0
    glb = read_glb(written["glb"])
    size = float(np.ptp(rig.rest, axis=0).max())
    by_name = {p.name: k for k, p in enumerate(rig.head.parts)}
    for k in (0, 3, 6, len(params) - 1):
        want = rig.rest + rig.operator @ (rig.unit_basis() @ params[k])
        got = evaluate_glb(glb, k / FPS)
        for mesh in glb.meshes:
            i = by_name[gltf.nodes[mesh.node].extras["avhead_part"]]
            a, b = rig.head.offsets[i], rig.head.offsets[i + 1]
            assert np.abs(got[mesh.node] - want[a:b]).max() < 1e-5 * size
    # trimesh reads the same meshes, and their target names (it ignores morph targets)
    scene = trimesh.load(str(written["glb"]), force="scene", process=False)
    visible = [p for p in rig.head.parts if not re.search(HIDDEN_PARTS, p.name, re.IGNORECASE)]
    assert len(scene.geometry) == len(visible)
    tri_face = scene.geometry["Face"]
    assert tri_face.metadata["targetNames"][1] == "AUV11"
    np.testing.assert_allclose(tri_face.vertices, rig.head.part("Face").vertices, atol=1e-5 * size)
    # the CSV (ARKit weights from the ICT-FaceKit reference rig) parses with its header
    back = read_live_link_csv(written["csv"])
    assert back["weights"].shape == (len(params), 52)
    jaw = (
        back["weights"][:, ARKIT_NAMES.index("jawOpen")]
        + back["weights"][:, ARKIT_NAMES.index("mouthLowerDownLeft")]
    )
    assert jaw[len(params) // 2] > jaw[0] + 0.1  # the open frame has the jaw/lip shapes on
    import soundfile as sf

    wav, rate = sf.read(written["wav"])
    assert rate == 16000 and len(wav) == len(audio)


def _arkit_glb(rig, path):
    """The synthetic head as a glb with ARKit morph targets made of its retargeted units."""
    from avhead.export.gltf import write_glb

    jaw = rig.displacement(np.array([0.0, 1.0, 0.0, 0.0]))
    stretch = rig.displacement(np.array([0.0, 0.0, 1.0, 0.0]))
    shapes = Blendshapes(
        ("jawOpen", "mouthStretchLeft", "eyeBlinkLeft"),
        np.stack([jaw, stretch, 0.1 * jaw]),
    )
    return write_glb(path, rig.head, blendshapes=shapes)


def test_head_with_arkit_morph_targets_is_driven_through_them(rig, tmp_path, candide):
    from avhead.face.animation import TalkingHead
    from avhead.retarget import build_rig
    from avhead.retarget.arkit import BlendshapeDrive, glb_blendshapes, head_blendshapes
    from tests.avhead._synthetic_heads import true_calibration

    path = _arkit_glb(rig, tmp_path / "arkit.glb")
    head = load_head(path)
    shapes = glb_blendshapes(path, head)
    assert shapes.names == ("eyeBlinkLeft", "jawOpen", "mouthStretchLeft")  # ARKit order
    glb_rig = build_rig(head, true_calibration(head), candide=candide)
    own = head_blendshapes(glb_rig)
    drive = BlendshapeDrive(glb_rig, blendshapes=own)
    assert drive.names == ("jawOpen", "mouthStretchLeft")
    u = np.array([[0.0, 0.5, 0.2, 0.0]])
    np.testing.assert_allclose(drive.weights(u)[0], [0.5, 0.2], atol=1e-3)  # float32 targets
    # rendered through its blendshapes, the head looks as through the rule it was made of
    with TalkingHead(glb_rig, size=(96, 72), drive="blendshapes") as th:
        by_shapes = next(th.frames(u))
    with TalkingHead(glb_rig, size=(96, 72), drive="retarget") as th:
        by_rule = next(th.frames(u))
        still = th.still()
    assert np.abs(by_shapes.astype(int) - by_rule.astype(int)).mean() < 1.0
    assert np.abs(by_shapes.astype(int) - still.astype(int)).mean() > 1.0


def test_glb_bad_input(rig, tmp_path):
    from avhead.export.gltf import read_glb, write_glb

    with pytest.raises(ConfigError, match=r"expected a \.glb file name"):
        write_glb(tmp_path / "x.gltf", rig.head)
    shapes = Blendshapes(("jawOpen",), np.zeros((1, rig.head.n_vertices, 3)))
    with pytest.raises(ConfigError, match=r"weights of shape \(n_frames, 1\)"):
        write_glb(tmp_path / "x.glb", rig.head, blendshapes=shapes, weights=np.zeros((3, 2)))
    with pytest.raises(ConfigError, match="fps must be"):
        write_glb(tmp_path / "x.glb", rig.head, blendshapes=shapes, weights=np.zeros((3, 1)))
    assert not (tmp_path / "x.glb").exists()
    (tmp_path / "bad.glb").write_bytes(b"glTF not really")
    with pytest.raises(HeadError, match="cannot read glTF file"):
        read_glb(tmp_path / "bad.glb")


# ------------------------------------------------------------------------------- CLI


def _cli(*args, cwd, capsys, monkeypatch):
    """Run ``avhead ARGS`` in-process in ``cwd``: (exit code, stdout, stderr)."""
    from avhead.cli import main

    monkeypatch.chdir(cwd)
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_animate_export_and_drive(rig, tmp_path, capsys, monkeypatch):
    params = _params(8)
    lines = ["time,AUV0,AUV11,AUV2,AUV14"] + [
        f"{k / FPS:.4f}," + ",".join(f"{v:.4f}" for v in row) for k, row in enumerate(params)
    ]
    (tmp_path / "p.csv").write_text("\n".join(lines) + "\n")
    glb = _arkit_glb(rig, tmp_path / "arkit.glb")
    run = {"cwd": tmp_path, "capsys": capsys, "monkeypatch": monkeypatch}
    code, _, err = _cli(
        "animate", "--params", "p.csv", "--head", str(glb), "--drive", "blendshapes",
        "--export", "glb,csv", "--no-video", "-o", "talk.mp4", **run,
    )  # fmt: skip
    assert code == 0, err
    assert (tmp_path / "talk.glb").is_file() and (tmp_path / "talk_arkit.csv").is_file()
    assert not (tmp_path / "talk.mp4").exists()
    from avhead.export.gltf import glb_json

    meshes = glb_json(tmp_path / "talk.glb")["meshes"]
    face = next(m for m in meshes if m["name"] == "Face")
    assert face["extras"]["targetNames"] == ["jawOpen", "mouthStretchLeft"]
    csv_back = read_live_link_csv(tmp_path / "talk_arkit.csv")
    jaw = csv_back["weights"][:, ARKIT_NAMES.index("jawOpen")]
    # (the CLI calibrates the glb automatically: a slightly other rig than the targets' own)
    np.testing.assert_allclose(jaw, np.clip(params[:, 1], 0, 1), atol=0.02)
    for args, message in [
        (["--export", "mp3"], "--export expects 'all' or a comma-separated list"),
        (["--no-video"], "--no-video writes nothing without --export"),
        (["--smoothness", "-1"], "--smoothness must be a number >= 0"),
        (["--export", "wav"], "--export wav needs the SPEECH file"),
    ]:
        code, _, err = _cli(
            "animate", "--params", "p.csv", "--head", str(glb), "-o", "x.mp4", *args, **run
        )  # fmt: skip
        assert code == 2 and err.startswith("avhead: error: "), err
        assert message in err and len(err.strip().splitlines()) == 1
    # a head without ARKit morph targets cannot be driven through them
    obj = rig.head.source
    code, _, err = _cli("fit", obj, "--auto", "--drive", "blendshapes", "-o", "c.json", **run)
    assert code == 2 and "carries no morph targets" in err
    assert not (tmp_path / "c.json").exists()
    code, out, err = _cli(
        "fit", str(glb), "--auto", "--drive", "blendshapes", "-o", "c.json", **run
    )
    assert code == 0, err
    assert "AUV11: relative residual" in out
    assert json.loads((tmp_path / "c.json").read_text())["options"]["drive"] == "blendshapes"


# --------------------------------------------------------------------------- three.js


@pytest.mark.slow
def test_glb_plays_in_threejs_in_headless_chromium(rig, tmp_path):
    """The exported glb opened by three.js's GLTFLoader in Chromium: its AnimationMixer sets the
    morph influences to the exported weights at each time, and the mouth region of the two
    screenshots (closed at t = 0, open mid-way) differs."""
    from avhead.export.talk import export_animation
    from avhead.export.threejs import find_three, view_glb

    if shutil.which("chromium") is None:
        pytest.skip("Debian package chromium is not installed")
    try:
        find_three()
    except ConfigError as exc:
        pytest.skip(str(exc))
    params = _params()
    written = export_animation(
        tmp_path / "talk.mp4", params=params, names=("AUV0", "AUV11", "AUV2", "AUV14"),
        rig=rig, fps=FPS, formats=("glb",),
    )  # fmt: skip
    k_open = int(np.argmax(params[:, 1]))
    shots = [tmp_path / "closed.png", tmp_path / "open.png"]
    seen = view_glb(written["glb"], [0.0, k_open / FPS], screenshots=shots, size=(160, 120))
    for state, k in zip(seen, (0, k_open), strict=True):
        assert state["clips"][0]["duration"] == pytest.approx((len(params) - 1) / FPS, abs=1e-4)
        face = next(m for m in state["morphs"] if m["name"] == "Face")
        influences = dict(zip(face["targets"], face["influences"], strict=True))
        assert influences["AUV11"] == pytest.approx(params[k, 1], abs=1e-5)
    from PIL import Image

    closed, opened = (np.asarray(Image.open(p).convert("RGB"), dtype=int) for p in shots)
    assert closed.shape == (120, 160, 3)
    assert closed.std() > 5  # the head is drawn, not a blank page
    assert np.abs(closed - opened).mean() > 0.5


def test_head_rotation_from_a_tracked_parameter_file(tmp_path):
    from avhead.export.talk import parse_formats, read_head_rotation

    path = tmp_path / "tracked.csv"
    path.write_text("time,rx,ry,rz,AUV11\n0,0.1,0.2,0.3,0\n0.04,0.0,-0.1,0.0,0.5\n")
    np.testing.assert_allclose(read_head_rotation(path, 2), [[0.2, 0.1, 0.3], [-0.1, 0.0, 0.0]])
    assert read_head_rotation(path, 3) is None  # another length: not this animation's rows
    path.write_text("time,AUV11\n0,0\n")
    assert read_head_rotation(path, 1) is None
    path.write_text("time,rx,ry,rz\n0,a,0,0\n")
    with pytest.raises(ConfigError, match="rx, ry, rz columns must hold numbers"):
        read_head_rotation(path, 1)
    assert parse_formats("all") == ("csv", "json", "glb", "wav")
    assert parse_formats("glb, CSV,glb") == ("glb", "csv")
    with pytest.raises(ConfigError, match="--export expects"):
        parse_formats(",")
