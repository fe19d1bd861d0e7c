"""The Candide-3 -> ARKit solver and heads driven through their own blendshapes (synthetic truth:
blendshapes made of the rig's own retargeted units, which the solver must recover)."""

import numpy as np
import pytest

from avhead.errors import ConfigError, HeadError
from avhead.face.head import load_head
from avhead.retarget.arkit import (
    ARKIT_NAMES,
    MOUTH_SHAPES,
    ArkitSolver,
    BlendshapeDrive,
    Blendshapes,
    arkit_name,
    head_blendshapes,
    transfer_blendshapes,
)


@pytest.fixture(scope="module")
def candide(data_dir):
    from avhead.candide import load_candide

    return load_candide(data_dir / "candide3/candide3.wfm")


@pytest.fixture(scope="module")
def rig(tmp_path_factory, candide):
    from avhead.retarget import build_rig
    from tests.avhead._synthetic_heads import synthetic_head, true_calibration

    head = load_head(synthetic_head(tmp_path_factory.mktemp("arkit"), candide))
    return build_rig(head, true_calibration(head), candide=candide)


def unit_shapes(rig, *, distractor=True) -> Blendshapes:
    """jawOpen = AUV11 at 1, mouthStretchLeft = AUV2 at 1, and a distractor moving the lips
    sideways (mouthLeft is not solved for; mouthSmileLeft is and must stay near 0)."""
    jaw = rig.displacement(np.array([0.0, 1.0, 0.0, 0.0]))
    stretch = rig.displacement(np.array([0.0, 0.0, 1.0, 0.0]))
    names, deltas = ["jawOpen", "mouthStretchLeft"], [jaw, stretch]
    if distractor:
        side = np.zeros_like(jaw)
        moving = np.linalg.norm(jaw, axis=1) > 0
        side[moving, 0] = 0.3 * np.linalg.norm(jaw[moving], axis=1)
        names.append("mouthSmileLeft")
        deltas.append(side)
    return Blendshapes(tuple(names), np.stack(deltas), "synthetic")


def test_arkit_names_and_normalisation():
    assert len(ARKIT_NAMES) == 52 and len(set(ARKIT_NAMES)) == 52
    assert set(MOUTH_SHAPES) <= set(ARKIT_NAMES)
    for given, want in [
        ("mouthSmile_L", "mouthSmileLeft"),
        ("MouthSmileRight", "mouthSmileRight"),
        ("eyeBlink.R", "eyeBlinkRight"),
        ("mouthFunnel", "mouthFunnel"),  # ends in "l", not a left half
        ("mouthPucker", "mouthPucker"),  # ends in "r"
        ("JAWOPEN", "jawOpen"),
        ("cheekRaiser_L", None),
        ("browInnerUp_L", None),  # a half of a single ARKit shape
    ]:
        assert arkit_name(given) == want, given


def test_solver_recovers_weights_of_unit_shaped_blendshapes(rig):
    solver = ArkitSolver().fit(rig, unit_shapes(rig))
    assert solver.names_ == ("jawOpen", "mouthStretchLeft", "mouthSmileLeft")
    w = solver.transform(np.array([[0.0, 0.4, 0.3, 0.0], [0.0, 1.5, -0.2, 0.0]]))
    np.testing.assert_allclose(w[0], [0.4, 0.3, 0.0], atol=1e-6)
    # bounded to [0, 1]: jawOpen saturates (the other shapes may take up some of the rest)
    assert w[1, 0] == pytest.approx(1.0) and np.all((w >= 0) & (w <= 1))
    res = solver.residual_
    assert res["AUV11"]["+0.5"] < 1e-4 and res["AUV2"]["+0.5"] < 1e-4  # (Gram-form rounding)
    assert res["AUV0"]["+0.5"] > 0.5  # the upper lip raiser has no shape to go to
    assert res["AUV11"]["-0.5"] > 0.99  # negative jaw drop: weights cannot go below 0
    report = solver.report()
    assert report["region_vertices"] == len(solver.region_) > 0
    # units given by name, in another order, missing ones count as 0
    w2 = solver.transform(np.array([[0.3, 0.4]]), names=["AUV2", "AUV11"])
    np.testing.assert_allclose(w2[0], [0.4, 0.3, 0.0], atol=1e-6)


def test_smoothness_trades_residual_for_smaller_steps(rig, rng):
    shapes = unit_shapes(rig)
    params = np.zeros((40, 4))
    params[:, 1] = 0.5 + 0.3 * np.sin(np.linspace(0, 3, 40)) + 0.1 * rng.standard_normal(40)
    rough = ArkitSolver().fit(rig, shapes)
    smooth = ArkitSolver(smoothness=2.0).fit(rig, shapes)
    w_r, w_s = rough.transform(params), smooth.transform(params)
    assert np.all((w_s >= 0) & (w_s <= 1))
    steps = lambda w: np.abs(np.diff(w[:, 0])).sum()  # noqa: E731
    assert steps(w_s) < 0.7 * steps(w_r)
    assert (
        smooth.relative_residual(params, w_s).mean() > rough.relative_residual(params, w_r).mean()
    )


def test_solver_bad_input(rig):
    with pytest.raises(ConfigError, match="none of the shapes to solve for"):
        ArkitSolver(shapes=("tongueOut",)).fit(rig, unit_shapes(rig))
    with pytest.raises(ConfigError, match="not fitted"):
        ArkitSolver().transform(np.zeros((1, 4)))
    with pytest.raises(ConfigError, match="smoothness must be"):
        ArkitSolver(smoothness=-1).fit(rig, unit_shapes(rig))
    solver = ArkitSolver().fit(rig, unit_shapes(rig))
    with pytest.raises(ConfigError, match=r"shape \(n_frames, 4\)"):
        solver.transform(np.zeros((3, 2)))
    with pytest.raises(ConfigError, match="fitted for AUV0, AUV11, AUV2, AUV14, not AUV1"):
        solver.transform(np.zeros((3, 1)), names=["AUV1"])
    with pytest.raises(ConfigError, match="finite"):
        solver.transform(np.full((1, 4), np.nan))
    with pytest.raises(ConfigError, match="vertices"):
        ArkitSolver().fit(rig, Blendshapes(("jawOpen",), np.zeros((1, 5, 3))))
    with pytest.raises(ConfigError, match="expected deltas of shape"):
        Blendshapes(("jawOpen", "mouthClose"), np.zeros((1, 5, 3)))


def test_blendshape_drive_matches_the_retargeting_it_was_made_of(rig):
    drive = BlendshapeDrive(rig, blendshapes=unit_shapes(rig, distractor=False))
    u = np.array([[0.0, 0.35, 0.2, 0.0]])
    w = drive.weights(u)
    # up to the solver's ridge (1e-6 of the mean diagonal of BᵀB); the head is ~10 units
    np.testing.assert_allclose(drive.vertices(w[0]), rig.deform_units(u[0]), atol=1e-5)
    assert drive.moving.sum() > 0


def test_transfer_to_a_refined_head_commutes_with_refinement(rig):
    from avhead.face.mouth import refine_faces

    head = rig.head
    shapes = unit_shapes(rig, distractor=False)
    mask = np.zeros(len(head.faces), dtype=bool)
    mask[: len(head.faces) // 3] = True
    refined = refine_faces(head, mask)
    moved = transfer_blendshapes(shapes, head, refined)
    assert moved.n_vertices == refined.n_vertices > head.n_vertices
    # refining the deformed head gives the deformed refined head
    deformed = head.with_vertices(head.vertices + shapes.deltas[0])
    once = refine_faces(deformed, mask)
    np.testing.assert_allclose(once.vertices, refined.vertices + moved.deltas[0], atol=1e-9)


def test_head_without_morph_targets_cannot_be_driven_by_them(rig):
    with pytest.raises(HeadError, match="carries no morph targets"):
        head_blendshapes(rig)
