import json

import numpy as np
import pytest

from avhead.cli import main
from avhead.face.head import load_head

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def candide(data_dir):
    from avhead.candide import load_candide

    return load_candide(data_dir / "candide3/candide3.wfm")


@pytest.fixture(scope="module")
def files(tmp_path_factory, candide):
    import soundfile as sf

    from avhead.face.calibration import save_calibration
    from tests.avhead._synthetic_heads import synthetic_head, true_calibration

    folder = tmp_path_factory.mktemp("cli")
    head = synthetic_head(folder, candide)
    cal = save_calibration(true_calibration(load_head(head)), folder / "cal.json")
    rate = 16000
    speech = folder / "speech.wav"
    sf.write(speech, 0.1 * np.sin(2 * np.pi * 200 * np.arange(rate // 2) / rate), rate)
    params = folder / "params.csv"
    t = np.arange(12) / 25
    rows = "\n".join(f"{ti:.4f},0.1,{0.8 * np.sin(np.pi * ti / t[-1]):.4f},0,0" for ti in t)
    params.write_text("time_s,AUV0,AUV11,AUV2,AUV14\n" + rows + "\n")
    return {"head": head, "cal": cal, "speech": speech, "params": params, "folder": folder}


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("AVHEAD_CACHE", str(tmp_path / "cache"))


def test_animate_with_params_and_speech(files, tmp_path, capsys):
    from avhead.video import probe

    out = tmp_path / "talk.mp4"
    code = main(
        [
            "animate",
            str(files["speech"]),
            "--params",
            str(files["params"]),
            "--head",
            str(files["head"]),
            "--calibration",
            str(files["cal"]),
            "--size",
            "96x72",
            "-o",
            str(out),
        ]
    )
    assert code == 0
    info = probe(out)
    assert info.n_frames == 12 and info.has_audio and (info.width, info.height) == (96, 72)
    assert abs(info.fps - 25) < 1e-6
    assert "12 frames at 25 fps" in capsys.readouterr().out


def test_animate_silent_with_fps(files, tmp_path):
    out = tmp_path / "silent.mp4"
    code = main(
        [
            "animate",
            "--params",
            str(files["params"]),
            "--head",
            str(files["head"]),
            "--calibration",
            str(files["cal"]),
            "--size",
            "64x48",
            "--fps",
            "30",
            "-o",
            str(out),
        ]
    )
    assert code == 0
    from avhead.video import probe

    info = probe(out)
    assert not info.has_audio and abs(info.fps - 30) < 1e-6


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--size", "640x"], "--size must look like 640x480"),
        (["--size", "641x480"], "must be even"),
        (["--fps", "-1"], "--fps must be a number > 0"),
        (["--params", "MISSING"], "cannot read parameter file"),
        (["--model", "m.avhmm"], "--model needs the SPEECH file"),
        (["--calibration", "MISSINGCAL"], "cannot read calibration file"),
        (["-o", "OUT.avi"], "expected an .mp4 file name"),
    ],
)
def test_animate_bad_input_exits_2_and_writes_nothing(files, tmp_path, capsys, extra, match):
    out = tmp_path / "out.mp4"
    args = {
        "--params": str(files["params"]),
        "--head": str(files["head"]),
        "--calibration": str(files["cal"]),
        "-o": str(out),
    }
    for flag, value in zip(extra[::2], extra[1::2], strict=True):
        if flag == "--model":
            args.pop("--params")
        args[flag] = (
            value.replace("MISSINGCAL", str(tmp_path / "nope.json"))
            .replace("MISSING", str(tmp_path / "nope.csv"))
            .replace("OUT.avi", str(tmp_path / "out.avi"))
        )
    argv = ["animate"] + [x for kv in args.items() for x in kv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("avhead: error:") and match in err and "Traceback" not in err
    assert not out.exists() and not (tmp_path / "out.avi").exists()


def test_animate_unknown_head(files, tmp_path, capsys):
    code = main(
        [
            "animate",
            "--params",
            str(files["params"]),
            "--head",
            "no-such-head",
            "-o",
            str(tmp_path / "x.mp4"),
        ]
    )
    assert code == 2 and "neither a reference head" in capsys.readouterr().err


def test_fit_auto_and_rig(files, tmp_path, capsys):
    out = tmp_path / "auto.json"
    rig = tmp_path / "rig.npz"
    assert main(["fit", str(files["head"]), "--auto", "-o", str(out), "--rig", str(rig)]) == 0
    data = json.loads(out.read_text())
    assert data["format"] == "avhead-calibration" and data["fit"]["method"] == "auto"
    from avhead.retarget import load_rig

    assert load_rig(rig, head=load_head(files["head"])).operator.nnz > 0
    capsys.readouterr()
    assert main(["fit", str(files["head"]), "--auto", "-o", str(tmp_path), "-q"]) == 2
    assert "is a folder" in capsys.readouterr().err


@pytest.mark.gui
def test_fit_screenshot(files, tmp_path):
    shot = tmp_path / "fit.png"
    out = tmp_path / "never.json"
    code = main(
        [
            "fit",
            str(files["head"]),
            "--calibration",
            str(files["cal"]),
            "-o",
            str(out),
            "--screenshot",
            str(shot),
        ]
    )
    assert code == 0 and shot.stat().st_size > 1000 and not out.exists()


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    from avhead.synthetic import make_synthetic_corpus
    from avhead.training import TrainingSettings, train_model

    folder = tmp_path_factory.mktemp("model")
    corpus = make_synthetic_corpus(folder / "corpus", n_utterances=4, duration_s=(1.0, 1.5))
    path = folder / "tiny.avhmm"
    train_model(
        corpus, settings=TrainingSettings(n_states=3, n_mixtures=1, n_iter=3, covariance="diag")
    ).save(path)
    return path


def test_animate_from_speech_with_a_model(files, tiny_model, tmp_path, capsys):
    from avhead.video import probe

    out = tmp_path / "model.mp4"
    code = main(
        [
            "animate",
            str(files["speech"]),
            "--model",
            str(tiny_model),
            "--head",
            str(files["head"]),
            "--calibration",
            str(files["cal"]),
            "--size",
            "64x48",
            "-o",
            str(out),
        ]
    )
    assert code == 0
    info = probe(out)
    assert info.has_audio and info.n_frames == 12  # 0.5 s of speech at the model's 25 fps
    assert "AUV0, AUV11, AUV2, AUV14" in capsys.readouterr().out
    bad = tmp_path / "bad.avhmm"
    bad.write_bytes(b"not a model")
    assert (
        main(
            [
                "animate",
                str(files["speech"]),
                "--model",
                str(bad),
                "--head",
                str(files["head"]),
                "-o",
                str(tmp_path / "b.mp4"),
            ]
        )
        == 2
    )
    assert not (tmp_path / "b.mp4").exists()


def _checker(path, size=64):
    from PIL import Image

    yy, xx = np.mgrid[:size, :size]
    img = np.zeros((size, size, 3), np.uint8)
    img[((yy // 8 + xx // 8) % 2) == 0] = (200, 40, 40)
    Image.fromarray(img).save(path)
    return path


def test_an_untextured_head_warns_once_and_texture_fixes_it(files, tmp_path, caplog):
    import logging

    from avhead.face.head import _WARNED_UNTEXTURED, warn_if_untextured, with_texture

    head = load_head(files["head"])  # OBJ with UVs, its material has no image
    _WARNED_UNTEXTURED.discard(head.source)
    with caplog.at_level(logging.WARNING, logger="avhead.face.head"):
        assert warn_if_untextured(head) and warn_if_untextured(head)
    warnings = [r for r in caplog.records if "has no texture image" in r.getMessage()]
    assert len(warnings) == 1 and "--texture IMAGE" in warnings[0].getMessage()  # once
    image = _checker(tmp_path / "skin.png")
    textured = load_head(files["head"], texture=image)
    assert not warn_if_untextured(textured)
    face = next(p for p in textured.parts if p.name == "Face")
    assert face.texture is not None and face.texture.shape == (64, 64, 3)
    assert not warn_if_untextured(with_texture(head, image))
    from avhead.errors import HeadError

    with pytest.raises(HeadError, match="cannot read texture image"):
        load_head(files["head"], texture=tmp_path / "missing.jpg")


def test_animate_and_fit_take_a_texture(files, tmp_path, capsys):
    from avhead.face.head import _WARNED_UNTEXTURED
    from avhead.video import read_video

    image = _checker(tmp_path / "skin.png")
    _WARNED_UNTEXTURED.clear()
    base = ["animate", "--params", str(files["params"]), "--head", str(files["head"]),
            "--calibration", str(files["cal"]), "--size", "96x72"]  # fmt: skip
    capsys.readouterr()
    assert main([*base, "-o", str(tmp_path / "grey.mp4")]) == 0
    assert capsys.readouterr().err.count("has no texture image") == 1  # the CLI's log: once
    assert main([*base, "--texture", str(image), "-o", str(tmp_path / "tex.mp4")]) == 0
    assert "has no texture image" not in capsys.readouterr().err
    grey = read_video(tmp_path / "grey.mp4")[0][0].astype(float)
    tex = read_video(tmp_path / "tex.mp4")[0][0].astype(float)
    # the checkerboard's red squares show on the face
    assert (tex[..., 0] - tex[..., 1]).max() > (grey[..., 0] - grey[..., 1]).max() + 40
    assert main([*base, "--texture", str(tmp_path / "no.png"), "-o", str(tmp_path / "x.mp4")]) == 2
    assert "cannot read texture image" in capsys.readouterr().err
    assert not (tmp_path / "x.mp4").exists()
    out = tmp_path / "cal.json"
    assert main(["fit", str(files["head"]), "--texture", str(image), "--auto", "-o", str(out)]) == 0
