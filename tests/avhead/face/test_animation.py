import numpy as np
import pytest

from avhead.errors import ConfigError
from avhead.face.animation import (
    animate_params,
    check_params,
    get_rig,
    read_params_csv,
    render_still,
    write_talking_head,
)
from avhead.face.head import load_head

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def candide(data_dir):
    from avhead.candide import load_candide

    return load_candide(data_dir / "candide3/candide3.wfm")


@pytest.fixture(scope="module")
def rig(tmp_path_factory, candide):
    from avhead.retarget import build_rig
    from tests.avhead._synthetic_heads import synthetic_head, true_calibration

    head = load_head(synthetic_head(tmp_path_factory.mktemp("anim"), candide))
    return build_rig(head, true_calibration(head), candide=candide)


def _jaw(n, amount=0.8):
    p = np.zeros((n, 4))
    p[:, 1] = amount * np.sin(np.linspace(0, np.pi, n))
    return p


def test_animate_params_frames_open_the_mouth(rig):
    frames = list(animate_params(_jaw(5), rig=rig, fps=25, size=(80, 60)))
    assert len(frames) == 5 and frames[0].shape == (60, 80, 3)
    still = render_still(rig, size=(80, 60))
    assert np.array_equal(frames[0], still)  # the sequence starts closed
    assert not np.array_equal(frames[2], still)  # jaw drop shows
    from avhead.face.animation import TalkingHead

    with TalkingHead(rig, size=(80, 60)) as th:
        wired = next(th.frames(_jaw(1), wireframe=True))
    assert not np.array_equal(wired, frames[0])  # the Candide-3 overlay is drawn


def test_write_talking_head_with_speech(rig, tmp_path):
    from avhead.video import probe, read_audio

    rate = 16000
    audio = 0.1 * np.sin(2 * np.pi * 220 * np.arange(int(0.4 * rate)) / rate)
    path = write_talking_head(
        tmp_path / "talk.mp4",
        _jaw(10),
        rig=rig,
        fps=25,
        size=(80, 60),
        audio=audio,
        sample_rate=rate,
    )
    info = probe(path)
    assert info.n_frames == 10 and (info.width, info.height) == (80, 60) and info.has_audio
    y, sr = read_audio(path)
    assert sr == rate and abs(len(y) - len(audio)) < 0.05 * rate


@pytest.mark.parametrize(
    ("params", "kwargs", "match"),
    [
        (np.zeros((3, 2)), {}, r"expected parameters of shape \(n_frames, 4\)"),
        (np.zeros((0, 4)), {}, "has no frames"),
        (np.full((3, 4), np.nan), {}, "frame 0 holds NaN"),
        (np.zeros((3, 4)), {"size": (81, 60)}, "video size must be even"),
        (
            np.zeros((3, 4)),
            {"size": (8, 60)},
            r"size width \(pixels\) must be an integer >= 16, got 8",
        ),
        (np.zeros((3, 4)), {"fps": 0}, "fps must be a number > 0, got 0"),
        (np.zeros((3, 4)), {"audio": np.zeros(100)}, "sample_rate must be given"),
    ],
)
def test_write_talking_head_bad_input_writes_nothing(rig, tmp_path, params, kwargs, match):
    out = tmp_path / "bad.mp4"
    args = {"rig": rig, "fps": 25, "size": (80, 60), **kwargs}
    with pytest.raises(ConfigError, match=match):
        write_talking_head(out, params, **args)
    assert not out.exists() and not list(tmp_path.iterdir())


def test_check_params_unknown_unit(candide):
    with pytest.raises(ConfigError, match="no animation unit 'AUV99'"):
        check_params(np.zeros((2, 1)), ["AUV99"], candide)
    with pytest.raises(ConfigError, match="at least one"):
        check_params(np.zeros((2, 0)), [])


def test_read_params_csv(tmp_path, candide):
    good = tmp_path / "p.csv"
    good.write_text("time,rx,AUV0,AUV11,lost\n0.00,0.1,0.1,0.2,0\n0.04,0.1,0.2,0.4,0\n")
    times, values, names = read_params_csv(good, candide=candide)
    assert names == ("AUV0", "AUV11")
    assert np.allclose(times, [0, 0.04]) and np.allclose(values, [[0.1, 0.2], [0.2, 0.4]])
    cases = [
        ("AUV0,AUV11\n0.1,0.2\n", "no time column"),
        ("time_s,rx\n0,1\n", "no column is a Candide-3 animation unit"),
        ("time_s,AUV11\n0,x\n", "line 2: expected numbers"),
        ("time_s,AUV11\n0,1,2\n", "line 2: expected 2 fields, found 3"),
        ("time_s,AUV11\n0.04,1\n0.0,1\n", "line 3: times must increase"),
        ("time_s,AUV11\n", "at least one row"),
        ("time_s,AUV11\n0,inf\n", "must be finite"),
    ]
    for i, (text, match) in enumerate(cases):
        path = tmp_path / f"bad{i}.csv"
        path.write_text(text)
        with pytest.raises(ConfigError, match=match):
            read_params_csv(path, candide=candide)
    with pytest.raises(ConfigError, match="cannot read parameter file"):
        read_params_csv(tmp_path / "missing.csv", candide=candide)


def test_get_rig_caches_on_disk(tmp_path, monkeypatch, candide):
    import avhead.face.animation as animation
    from avhead.face.calibration import save_calibration
    from tests.avhead._synthetic_heads import synthetic_head, true_calibration

    monkeypatch.setenv("AVHEAD_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(animation, "_MEMORY", {})
    path = synthetic_head(tmp_path, candide)
    cal = save_calibration(true_calibration(load_head(path)), tmp_path / "cal.json")
    first = get_rig(path, calibration=cal, candide=candide)
    cached = list((tmp_path / "cache" / "rigs").glob("*.npz"))
    assert len(cached) == 1
    monkeypatch.setattr(animation, "_MEMORY", {})
    again = get_rig(path, calibration=cal, candide=candide)
    assert (again.operator != first.operator).nnz == 0
    assert get_rig(first) is first
    rig_file = first.save(tmp_path / "rig.npz")
    assert (
        get_rig(path, calibration=rig_file, candide=candide).head.n_vertices
        == first.head.n_vertices
    )
