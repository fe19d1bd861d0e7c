import json

import numpy as np
import pytest

from avhead.candide import Pose
from avhead.errors import CalibrationError
from avhead.face.calibration import (
    DEFAULT_OPTIONS,
    Calibration,
    auto_calibrate,
    candide_vertices,
    coarse_calibration,
    load_calibration,
    save_calibration,
)
from avhead.face.head import load_head


@pytest.fixture(scope="module")
def candide(data_dir):
    from avhead.candide import load_candide

    return load_candide(data_dir / "candide3/candide3.wfm")


@pytest.fixture(scope="module")
def synth(tmp_path_factory, candide):
    from tests.avhead._synthetic_heads import synthetic_head

    return load_head(synthetic_head(tmp_path_factory.mktemp("cal"), candide))


def _cal(**kw):
    base = {
        "head": "h.obj",
        "pose": Pose(rotation=(0.1, -0.2, 0.3), scale=2.5, translation=(1.0, 2.0, 3.0)),
        "shape_units": {"Head height": 0.25, "Mouth width": -0.125},
        "roles": {"Face": "skin"},
    }
    base.update(kw)
    return Calibration(**base)


def test_json_round_trip_is_identical(tmp_path):
    cal = _cal(options={"interpolation": "paper", "fade_radius": 0.5})
    a = save_calibration(cal, tmp_path / "a.json")
    back = load_calibration(a)
    assert back == cal
    b = save_calibration(back, tmp_path / "b.json")
    assert a.read_bytes() == b.read_bytes()
    data = json.loads(a.read_text())
    assert data["format"] == "avhead-calibration" and data["version"] == 1
    assert data["options"]["interpolation"] == "paper"
    assert set(data["options"]) == set(DEFAULT_OPTIONS)


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(format="other"), "expected calibration format 'avhead-calibration'"),
        (lambda d: d.update(version=99), "expected calibration format version 1, found 99"),
        (lambda d: d["pose"].pop("scale"), "malformed field"),
        (lambda d: d["pose"].update(rotation=[1, 2]), "rotation and translation need 3"),
        (lambda d: d["pose"].update(scale=-1), "scale must be positive"),
        (lambda d: d["pose"].update(translation=[1, "x", 3]), "malformed field"),
        (lambda d: d["shape_units"].update(x=float("nan")), "must be finite"),
        (lambda d: d["options"].update(colour="red"), "unknown option 'colour'"),
        (lambda d: d["options"].update(interpolation="rbf"), "must be one of barycentric, paper"),
        (lambda d: d["options"].update(fade_radius=0), "'fade_radius' must be a number > 0, got 0"),
        (
            lambda d: d["options"].update(candidates=2.5),
            "'candidates' must be an integer >= 1, got 2.5",
        ),
        (lambda d: d["options"].update(rigid_compensation=1), "must be true or false"),
        (lambda d: d["roles"].update(Face="hair"), "role 'hair' of part 'Face'"),
    ],
)
def test_bad_fields(tmp_path, mutate, match):
    data = _cal().to_dict()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match=match):
        load_calibration(path)


def test_unreadable_files(tmp_path):
    with pytest.raises(CalibrationError, match="cannot read calibration file"):
        load_calibration(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        load_calibration(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(CalibrationError, match="expected calibration format"):
        load_calibration(bad)


def test_candide_vertices_apply_pose_and_shape(candide):
    cal = _cal()
    pts = candide_vertices(cal, candide)
    local = candide.shape(shape_params=cal.shape_vector(candide))
    assert np.allclose(pts, cal.pose.apply(local))
    with pytest.raises(Exception, match="no shape unit 'Ear size'"):
        _cal(shape_units={"Ear size": 1.0}).shape_vector(candide)


def _pose_error(cal, candide):
    from tests.avhead._synthetic_heads import POSE

    truth = POSE.apply(candide.vertices)
    got = candide_vertices(cal, candide)
    return float(np.sqrt(np.mean(np.sum((got - truth) ** 2, axis=1)))) / (
        POSE.scale * np.ptp(candide.vertices[:, 1])
    )


def test_auto_calibration_recovers_a_known_placement(synth, candide):
    coarse, info = coarse_calibration(synth, candide=candide)
    assert {"nose_tip", "mouth", "upper_lip", "lower_lip"} <= set(info["landmarks"])
    cal = auto_calibrate(synth, candide=candide)
    # Candide-3 put back on its own (placed) surface: within 3 % of the face height, RMS
    assert _pose_error(coarse, candide) < 0.15
    assert _pose_error(cal, candide) < 0.03
    assert cal.fit["method"] == "auto"
    assert cal.head_sha256 == synth.sha256
    assert cal.roles == synth.roles


@pytest.mark.realdata
@pytest.mark.slow
@pytest.mark.parametrize("name", ["lee-perry-smith", "ict-facekit"])
def test_auto_calibration_on_reference_heads(name, candide):
    head = load_head(name)
    cal = auto_calibrate(head, candide=candide)
    pts = candide_vertices(cal, candide)
    lm = cal.fit["landmarks"]
    face_h = cal.pose.scale * np.ptp(candide.vertices[:, 1])
    nose = int(np.argmax(candide.vertices[:, 2]))
    # the nose tip and the mouth line land on the head's profile landmarks
    assert np.linalg.norm(pts[nose] - lm["nose_tip"]) < 0.06 * face_h
    assert np.linalg.norm(pts[87] - lm["mouth"]) < 0.06 * face_h
    assert cal.fit["rms_point_to_plane"] < 0.02
