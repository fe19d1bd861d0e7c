import numpy as np
import pytest

from avhead.errors import CalibrationError
from avhead.face.head import load_head
from avhead.face.mouth import cut_along_path, refine_faces, surface_graph


@pytest.fixture(scope="module")
def candide(data_dir):
    from avhead.candide import load_candide

    return load_candide(data_dir / "candide3/candide3.wfm")


@pytest.fixture(scope="module")
def closed(tmp_path_factory, candide):
    from tests.avhead._synthetic_heads import synthetic_head

    return load_head(
        synthetic_head(tmp_path_factory.mktemp("mouth"), candide, closed_mouth=True, extras=False)
    )


def _edge_face_counts(head):
    wf = head.welded_faces
    e = np.sort(np.concatenate([wf[:, [0, 1]], wf[:, [1, 2]], wf[:, [2, 0]]]), 1)
    return np.unique(e, axis=0, return_counts=True)[1]


def test_refinement_keeps_the_surface_and_leaves_no_t_junctions(closed, rng):
    mask = rng.random(len(closed.faces)) < 0.2
    fine = refine_faces(closed, mask)
    assert len(fine.faces) > len(closed.faces) + 3 * mask.sum()
    # every edge still has one or two triangles: no T-junction, no crack
    assert _edge_face_counts(fine).max() <= 2
    assert _edge_face_counts(fine).max() == _edge_face_counts(closed).max()

    # the area (so the surface) is unchanged, and new UVs are midpoints of their edge
    def area(h):
        t = h.vertices[h.faces]
        return np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()

    assert area(fine) == pytest.approx(area(closed), rel=1e-9)
    face = fine.parts[0]
    n0 = closed.parts[0].n_vertices
    assert np.allclose(face.uv[:n0], closed.parts[0].uv)
    with pytest.raises(CalibrationError, match="one entry per face"):
        refine_faces(closed, mask[:-1])


def test_cut_opens_the_surface_along_the_lip_line(closed, candide):
    from scipy.sparse.csgraph import dijkstra

    from avhead.face.calibration import candide_vertices
    from avhead.face.mouth import CAVITY_NAME, lip_line, prepare_mouth
    from tests.avhead._synthetic_heads import POSE, true_calibration

    points = candide_vertices(true_calibration(closed), candide)
    up, forward = POSE.matrix[:, 1], POSE.matrix[:, 2]
    prepared, report = prepare_mouth(closed, points, up=up, forward=forward, max_rounds=0)
    assert report["cut"] and not report["open"]
    path = np.array(report["lip_line"])
    pos = closed.welded_vertices
    # the lip line runs from corner to corner along the welded lips (Candide-3's mouth line)
    width = np.linalg.norm(points[88] - points[89])
    assert np.linalg.norm(pos[path[0]] - points[89]) < 0.1 * width
    assert np.linalg.norm(pos[path[-1]] - points[88]) < 0.1 * width
    local_y = (pos[path] - np.asarray(POSE.translation)) @ POSE.matrix[:, 1] / POSE.scale
    assert np.all(np.abs(local_y - candide.vertices[87, 1]) < 0.03)
    # a cavity closes the opening, welded to both lips
    cavity = prepared.part(CAVITY_NAME)
    assert cavity.role == "skin" and cavity.uv is None
    rim = set(path.tolist())
    assert rim <= set(cavity.weld.tolist())
    # across the cut, lips are far apart along the skin of the face alone
    face_only = prepared.with_roles({CAVITY_NAME: "other"})
    g = surface_graph(face_only)
    mid = path[len(path) // 2]
    twin = [
        w
        for w in np.unique(prepared.weld)
        if w >= closed.n_welded and np.allclose(prepared.welded_vertices[w], pos[mid])
    ]
    assert len(twin) == 1
    assert dijkstra(g, indices=[mid])[0][twin[0]] > 0.3 * width
    with pytest.raises(CalibrationError, match="at least 3 vertices"):
        cut_along_path(closed, path[:2], up)
    band = np.zeros(closed.n_welded, dtype=bool)
    with pytest.raises(CalibrationError, match="cannot find the lip line"):
        lip_line(closed, (int(path[0]), int(path[-1])), band=band)
