import numpy as np
import pytest

from avhead.candide import MOUTH_UNITS, rotation_matrix
from avhead.errors import CalibrationError
from avhead.face.head import load_head
from avhead.retarget import build_rig, load_rig
from avhead.retarget.operator import REGION_FACE

UPPER_LOWER = ((81, 83), (82, 84), (87, 40), (7, 8), (79, 85), (80, 86))


@pytest.fixture(scope="module")
def candide(data_dir):
    from avhead.candide import load_candide

    return load_candide(data_dir / "candide3/candide3.wfm")


@pytest.fixture(scope="module")
def synth(tmp_path_factory, candide):
    from tests.avhead._synthetic_heads import synthetic_head

    return load_head(synthetic_head(tmp_path_factory.mktemp("rt"), candide))


@pytest.fixture(scope="module")
def rigs(synth, candide):
    from tests.avhead._synthetic_heads import true_calibration

    cal = true_calibration(synth)
    return {
        "barycentric": build_rig(synth, cal, candide=candide),
        "paper": build_rig(synth, cal, candide=candide, interpolation="paper"),
        "plain": build_rig(synth, cal.with_options(rigid_compensation=False), candide=candide),
    }


def _control_stacked(rig):
    """One stacked vertex per active control point."""
    first = {}
    for i, w in enumerate(rig.head.weld.tolist()):
        first.setdefault(w, i)
    active = np.nonzero(rig.control >= 0)[0]
    return active, np.array([first[int(rig.control[j])] for j in active])


@pytest.mark.parametrize("rule", ["barycentric", "paper", "plain"])
def test_control_points_reproduced_exactly(rigs, rule, rng):
    rig = rigs[rule]
    names = list(rig.candide.animation_names)
    values = rng.normal(0, 0.5, len(names))
    candide_d = rig.unit_basis(names) @ values
    head_d = rig.displacement(values, names)
    active, stacked = _control_stacked(rig)
    assert np.allclose(head_d[stacked], candide_d[active], atol=1e-10)


@pytest.mark.parametrize("rule", ["barycentric", "paper", "plain"])
def test_zero_units_leave_the_head_unchanged(rigs, rule):
    rig = rigs[rule]
    assert np.array_equal(rig.deform_units(np.zeros(4)), rig.rest)
    assert np.array_equal(rig.deform(rig.candide_rest), rig.rest)


def _rigid_error(rig, rotation, translation, *, face_only=False):
    """Max distance between the retargeted head and the rigidly moved head, in face heights
    (over the interpolated face region only if ``face_only``)."""
    center = rig.candide_rest.mean(0)
    rot = rotation_matrix(*rotation)

    def move(p):
        return (p - center) @ rot.T + center + np.asarray(translation)

    got = rig.deform(move(rig.candide_rest))
    face = np.ptp(rig.candide_rest[:, 1])
    err = np.linalg.norm(got - move(rig.rest), axis=1)
    if face_only:
        err = err[rig.region[rig.head.weld] == REGION_FACE]
    return float(np.max(err) / face)


def test_rigid_motion_of_candide(rigs):
    face = np.ptp(rigs["barycentric"].candide_rest[:, 1])
    small_rot, shift = (0.05, 0.1, -0.04), (0.1 * face, -0.05 * face, 0.02 * face)
    # the barycentric rule with the skull's rigid motion compensated: exact
    assert _rigid_error(rigs["barycentric"], small_rot, shift) < 1e-9
    # plain barycentric: exact for translations of the interpolated face, not for rotations
    assert _rigid_error(rigs["plain"], (0, 0, 0), shift, face_only=True) < 1e-9
    assert _rigid_error(rigs["plain"], small_rot, (0, 0, 0), face_only=True) > 1e-4
    # outside the face the faded rule cannot follow a translation without the compensation
    assert _rigid_error(rigs["plain"], (0, 0, 0), shift) > 1e-3


def test_paper_rule_is_linear_not_affine(rigs):
    rig = rigs["paper"]
    face_ids = np.nonzero(rig.region[rig.head.weld] == REGION_FACE)[0]
    face = np.ptp(rig.candide_rest[:, 1])
    rot = rotation_matrix(0.05, 0.1, -0.04)
    # move the control points (head vertices) themselves rigidly
    ctrl = np.zeros_like(rig.candide_rest)
    active = rig.control >= 0
    ctrl[active] = rig.head.welded_vertices[rig.control[active]]
    # eq. 4 reproduces rotations about the head's origin on the interpolated face ...
    got = (rig.rest + rig.operator @ (ctrl @ rot.T - ctrl))[face_ids]
    assert np.allclose(got, rig.rest[face_ids] @ rot.T, atol=1e-8 * face)
    # ... but not translations, since the coefficients gamma = Z^-1 v do not sum to one
    t = np.array([0.1, 0.0, 0.0]) * face
    moved = (rig.rest + rig.operator @ np.where(active[:, None], t, 0.0))[face_ids]
    assert np.max(np.linalg.norm(moved - (rig.rest[face_ids] + t), axis=1)) > 1e-3 * face
    assert rig.report["paper_rule"]["max_abs_gamma_sum_minus_1"] > 0


@pytest.mark.parametrize("rule", ["barycentric", "paper"])
def test_welded_vertices_move_together_and_edges_stay_continuous(rigs, rule, rng):
    rig = rigs[rule]
    weld = rig.head.weld
    values = np.array([0.4, 0.8, 0.3, 0.5])
    d = rig.displacement(values)
    cd = rig.unit_basis() @ values
    c = rig.candide_rest
    e = np.unique(np.sort(rig.candide.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), 1), axis=0)
    lipschitz = np.max(
        np.linalg.norm(cd[e[:, 0]] - cd[e[:, 1]], axis=1)
        / np.linalg.norm(c[e[:, 0]] - c[e[:, 1]], axis=1).clip(1e-9)
    )
    wf = rig.head.welded_faces
    edges = np.unique(np.sort(wf[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), 1), axis=0)
    first = np.zeros(rig.head.n_welded, dtype=int)
    first[weld[::-1]] = np.arange(len(weld))[::-1]
    dw, xw = d[first], rig.rest[first]
    jump = np.linalg.norm(dw[edges[:, 0]] - dw[edges[:, 1]], axis=1)
    length = np.linalg.norm(xw[edges[:, 0]] - xw[edges[:, 1]], axis=1)
    # piecewise-linear in the parameterisation: no edge stretches much more than Candide-3's
    assert np.max(jump / length.clip(1e-12)) < 6 * lipschitz


def _assert_welded_rows_equal(rig):
    """Stacked vertices of one surface point have identical rows: UV seams cannot tear."""
    op = rig.operator.tocsr()
    weld = rig.head.weld
    order = np.argsort(weld, kind="stable")
    same = np.nonzero(np.diff(weld[order]) == 0)[0]
    assert len(same) > 0
    a, b = order[same], order[same + 1]
    assert (op[a] != op[b]).nnz == 0


def test_lips_stay_ordered(rigs, synth):
    rig = rigs["barycentric"]
    up = rig.calibration.pose.matrix[:, 1]
    pos = rig.head.welded_vertices
    for upper, lower in UPPER_LOWER:
        assert pos[rig.control[upper]] @ up >= pos[rig.control[lower]] @ up - 1e-9
    opened = rig.deform_units(np.array([0.0, 0.8, 0.0, 0.0]))
    first = {}
    for i, w in enumerate(rig.head.weld.tolist()):
        first.setdefault(w, i)
    for upper, lower in UPPER_LOWER:
        gap = (opened[first[int(rig.control[upper])]] - opened[first[int(rig.control[lower])]]) @ up
        assert gap > 0


def test_disconnected_parts(rigs):
    rig = rigs["barycentric"]
    up = rig.calibration.pose.matrix[:, 1]
    role = rig.head.vertex_role.astype(str)
    d = rig.displacement(np.array([0.0, 1.0, 0.0, 0.0]))  # jaw drop
    assert np.abs(d[role == "upper_teeth"]).max() == 0
    assert np.abs(d[role == "eyes"]).max() == 0
    lower = d[role == "lower_teeth"] @ up
    lip = rig.unit_basis()[[8, 40, 83, 84], :, 1] @ up
    assert np.all(lower < 0) and np.all(lower > 1.5 * lip.min())
    # rigid parts follow a rigid motion of Candide-3 exactly
    assert _rigid_error(rig, (0.05, -0.05, 0.02), (0.0, 0.0, 0.0)) < 1e-9


def test_rig_file_round_trip(rigs, synth, tmp_path, candide):
    rig = rigs["barycentric"]
    path = rig.save(tmp_path / "rig.npz")
    back = load_rig(path, head=synth, candide=candide)
    assert (back.operator != rig.operator).nnz == 0
    assert np.array_equal(back.control, rig.control)
    assert np.array_equal(back.region, rig.region)
    assert back.calibration == rig.calibration
    assert np.allclose(
        back.deform_units(np.array([0.2, 0.5, 0.1, 0.3])),
        rig.deform_units(np.array([0.2, 0.5, 0.1, 0.3])),
    )


def test_rig_file_errors(rigs, synth, tmp_path, candide):
    rig = rigs["barycentric"]
    with pytest.raises(CalibrationError, match="cannot read rig file"):
        load_rig(tmp_path / "missing.npz", head=synth)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(CalibrationError, match="cannot read rig file"):
        load_rig(bad, head=synth)
    path = rig.save(tmp_path / "rig.npz")
    moved = synth.with_vertices(synth.vertices * 1.01)
    with pytest.raises(CalibrationError, match="built for another head geometry"):
        load_rig(path, head=moved, candide=candide)
    import json

    with np.load(path) as data:
        arrays = dict(data)
    meta = json.loads(str(arrays["meta"]))
    meta["version"] = 7
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "v7.npz", **arrays)
    with pytest.raises(CalibrationError, match="rig format version 7 is not supported"):
        load_rig(tmp_path / "v7.npz", head=synth)


def test_deform_input_checks(rigs):
    from avhead.errors import ConfigError

    rig = rigs["barycentric"]
    with pytest.raises(ConfigError, match="expected Candide-3 vertices of shape"):
        rig.deform(np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="expected 4 unit values"):
        rig.deform_units(np.zeros(5))
    with pytest.raises(ConfigError, match="no animation unit 'AUV99'"):
        rig.deform_units(np.zeros(1), names=["AUV99"])


def test_projection_is_unique_and_complete(rigs):
    rig = rigs["barycentric"]
    used = np.unique(rig.candide.faces)
    assert np.all(rig.control[used] >= 0)
    assert len(np.unique(rig.control[used])) == len(used)
    unused = np.setdiff1d(np.arange(rig.candide.n_vertices), used)
    assert np.all(rig.control[unused] == -1)
    report = rig.report["projection"]
    assert report["remaining_jumps"] == []
    assert report["unused_candide_vertices"] == [int(i) for i in unused]


def test_frontal_parameterisation_for_heads_without_uvs(tmp_path, candide, rng):
    from tests.avhead._synthetic_heads import POSE, face_mesh, true_calibration, write_obj

    v, f, _uv = face_mesh(candide)
    path = write_obj(tmp_path / "nouv.obj", [("Face", POSE.apply(v), f, None)])
    head = load_head(path)
    cal = true_calibration(head)
    rig = build_rig(head, cal, candide=candide)
    assert rig.report["uv_source"] == "frontal"
    values = rng.normal(0, 0.5, 4)
    active, stacked = _control_stacked(rig)
    assert np.allclose(rig.displacement(values)[stacked], (rig.unit_basis() @ values)[active])
    with pytest.raises(CalibrationError, match="uv_source 'texture' needs UVs"):
        build_rig(head, cal.with_options(uv_source="texture"), candide=candide)


def test_closed_mouth_is_cut_and_closed_from_behind(tmp_path, candide):
    from tests.avhead._synthetic_heads import synthetic_head, true_calibration

    head = load_head(synthetic_head(tmp_path, candide, closed_mouth=True, extras=False))
    rig = build_rig(head, true_calibration(head), candide=candide)
    mouth = rig.report["mouth"]
    assert mouth["cut"] and not mouth["open"]
    assert "mouth cavity (generated)" in rig.head.part_names
    up = rig.calibration.pose.matrix[:, 1]
    opened = rig.deform_units(np.array([0.0, 0.8, 0.0, 0.0]))
    first = {}
    for i, w in enumerate(rig.head.weld.tolist()):
        first.setdefault(w, i)
    gap = (opened[first[int(rig.control[87])]] - opened[first[int(rig.control[40])]]) @ up
    assert gap > 0.05 * np.ptp(rig.candide_rest[:, 1])
    never = build_rig(head, true_calibration(head, cut_mouth="never"), candide=candide)
    assert not never.report["mouth"]["cut"]


def test_calibration_for_another_head(synth, candide):
    from tests.avhead._synthetic_heads import true_calibration

    cal = true_calibration(synth)
    cal = type(cal)(head=cal.head, pose=cal.pose, roles={"Hair": "other"})
    with pytest.raises(CalibrationError, match="names parts the head"):
        build_rig(synth, cal, candide=candide)


@pytest.mark.realdata
@pytest.mark.slow
@pytest.mark.parametrize("name", ["lee-perry-smith", "ict-facekit"])
def test_reference_heads_lips_neck_and_back_of_head(name, candide):
    from avhead.face.calibration import auto_calibrate

    head = load_head(name)
    rig = build_rig(head, auto_calibrate(head, candide=candide), candide=candide)
    assert rig.report["projection"]["remaining_jumps"] == []
    _assert_welded_rows_equal(rig)
    up = rig.calibration.pose.matrix[:, 1]
    pos = rig.head.welded_vertices
    face = np.ptp(rig.candide_rest[:, 1])
    for upper, lower in UPPER_LOWER:
        # touching lips: the inner lip lines may differ by a hair, never by a lip's height
        gap = (pos[rig.control[upper]] - pos[rig.control[lower]]) @ up
        assert gap >= -0.01 * face, (upper, lower, gap / face)
    opened = rig.deform_units(np.array([0.0, 0.8, 0.0, 0.0]))
    first = np.zeros(rig.head.n_welded, dtype=int)
    first[rig.head.weld[::-1]] = np.arange(rig.head.n_vertices)[::-1]
    for upper, lower in UPPER_LOWER:
        gap = (opened[first[rig.control[upper]]] - opened[first[rig.control[lower]]]) @ up
        assert gap > 0.02 * face, (upper, lower, gap / face)
    d = np.linalg.norm(rig.displacement(np.array([0.5, 1.0, 0.5, 0.5])), axis=1)
    pose = rig.calibration.pose
    local = (rig.rest - np.asarray(pose.translation)) @ pose.matrix / pose.scale
    skin = rig.head.role_mask("skin")
    back = skin & (local[:, 2] < -0.9)  # well behind the ears
    neck = skin & (local[:, 1] < -1.6)  # well below the chin
    assert back.sum() > 100 and neck.sum() > 50
    assert d.max() > 0.05 * pose.scale
    # still: under a thousandth of the mouth's largest motion
    assert d[back].max() < 1e-3 * d.max() and d[neck].max() < 1e-3 * d.max()


@pytest.mark.realdata
@pytest.mark.slow
def test_jaw_drop_against_ict_jaw_open(candide, data_dir):
    from avhead.face.calibration import auto_calibrate
    from avhead.retarget.compare import jaw_open_fit

    head = load_head("ict-facekit")
    rig = build_rig(head, auto_calibrate(head, candide=candide), candide=candide)
    result = jaw_open_fit(rig, data_dir / "heads/ict-facekit/ict_blendshape_deltas.npz")
    assert result["scale"] > 0
    assert result["relative_error"] < 0.9  # no displacement at all would be 1.0
    assert MOUTH_UNITS[1] == "AUV11"
