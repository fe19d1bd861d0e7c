import numpy as np
import pytest

from avhead.errors import HeadError
from avhead.face.head import ROLES, guess_role, load_head, resolve_head, vertex_normals


@pytest.fixture(scope="module")
def candide(data_dir):
    from avhead.candide import load_candide

    return load_candide(data_dir / "candide3/candide3.wfm")


@pytest.fixture(scope="module")
def synth_path(tmp_path_factory, candide):
    from tests.avhead._synthetic_heads import synthetic_head

    return synthetic_head(tmp_path_factory.mktemp("head"), candide)


@pytest.mark.parametrize(
    ("name", "material", "role"),
    [
        ("M_Face", None, "skin"),
        ("M_BackHead", None, "skin"),
        ("M_GumsTongue", None, "mouth"),
        ("M_Teeth", None, "teeth"),
        ("upper_teeth", None, "upper_teeth"),
        ("TeethLower", None, "lower_teeth"),
        ("tongue", None, "tongue"),
        ("M_IrisLeft", None, "eyes"),
        ("EyeballRight", None, "eyes"),
        ("M_EyeLashes", None, "other"),
        ("M_EyeOcclusion", None, "other"),
        ("mesh_0", "Skin_mat", "skin"),
        ("mesh_0", None, None),
    ],
)
def test_guess_role(name, material, role):
    assert guess_role(name, material) == role


def test_synthetic_obj_parts_roles_and_teeth_split(synth_path):
    head = load_head(synth_path)
    roles = head.roles
    assert roles["Face"] == "skin" and roles["Scalp"] == "skin"
    assert roles["EyeballLeft"] == "eyes" and roles["EyeballRight"] == "eyes"
    # one "Teeth" part with two arches -> split by the gap between them
    assert roles["Teeth:upper"] == "upper_teeth" and roles["Teeth:lower"] == "lower_teeth"
    up = np.asarray(head.up)
    assert (head.part("Teeth:upper").vertices @ up).min() > (
        head.part("Teeth:lower").vertices @ up
    ).max()
    face = head.part("Face")
    assert face.uv is not None and face.uv.shape == (face.n_vertices, 2)
    assert head.part("Teeth:upper").uv is None
    assert set(head.vertex_role) <= set(ROLES)


def test_obj_keeps_coincident_lip_vertices_apart(synth_path, candide):
    # Candide-3's inner lips are coincident but distinct vertices (81/83): the OBJ's own vertex
    # numbers keep them apart even though position and UV are equal.
    head = load_head(synth_path)
    face = head.part("Face")
    keys = np.round(face.vertices, 6)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    coincident = np.nonzero(counts[inverse] > 1)[0]
    assert len(coincident) > 0
    weld = head.weld[head.offsets[head.part_names.index("Face")] + coincident]
    assert len(np.unique(weld)) == len(coincident)


def test_role_override_and_errors(synth_path):
    head = load_head(synth_path, roles={"Teeth": "lower_teeth", "Scalp": "other"})
    assert head.roles["Teeth"] == "lower_teeth"  # not split when named
    assert head.roles["Scalp"] == "other"
    with pytest.raises(HeadError, match="role 'hair' for part 'Scalp' is not one of"):
        load_head(synth_path, roles={"Scalp": "hair"})
    with pytest.raises(HeadError, match="roles name a part 'Nose'"):
        load_head(synth_path, roles={"Nose": "skin"})
    with pytest.raises(HeadError, match="no part has the role 'skin'"):
        load_head(synth_path, roles={"Face": "other", "Scalp": "other"})


def test_weld_by_position_for_ply_and_glb(tmp_path, candide):
    import trimesh

    from tests.avhead._synthetic_heads import face_mesh

    v, f, uv = face_mesh(candide, rounds=1)
    mesh = trimesh.Trimesh(v, f, process=False)
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv)
    for suffix in (".ply", ".glb"):
        path = tmp_path / f"face{suffix}"
        mesh.export(path)
        head = load_head(path)
        assert head.n_vertices >= len(v)
        # coincident inner-lip vertices of a slit mouth are not welded (non-manifold guard)
        assert head.n_welded > len(np.unique(np.round(v, 6), axis=0))
        assert head.part_names


def test_with_vertices_and_normals(synth_path):
    head = load_head(synth_path)
    moved = head.with_vertices(head.vertices + 1.0)
    assert np.allclose(moved.vertices, head.vertices + 1.0)
    with pytest.raises(HeadError, match="expected vertices of shape"):
        head.with_vertices(head.vertices[:10])
    n = vertex_normals(head.part("Face").vertices, head.part("Face").faces)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)


def test_missing_unreadable_unsupported_empty(tmp_path):
    with pytest.raises(HeadError, match="neither a reference head"):
        load_head(tmp_path / "nope.obj")
    bad = tmp_path / "head.fbx"
    bad.write_bytes(b"x")
    with pytest.raises(HeadError, match=r"unsupported head format '\.fbx'"):
        load_head(bad)
    garbage = tmp_path / "garbage.glb"
    garbage.write_bytes(b"\x00\x01 definitely not a glb")
    with pytest.raises(HeadError, match="cannot read head file"):
        load_head(garbage)
    points = tmp_path / "points.obj"
    points.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(HeadError, match="holds no triangle mesh"):
        load_head(points)


def test_mesh_without_uvs(tmp_path):
    path = tmp_path / "nouv.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    head = load_head(path)  # loads: retargeting falls back to a frontal projection
    assert not head.skin_has_uv
    with pytest.raises(HeadError, match="has no texture coordinates"):
        load_head(path, require_uv=True)


def test_bad_texture_and_up(synth_path, tmp_path):
    bad = tmp_path / "tex.png"
    bad.write_bytes(b"not an image")
    with pytest.raises(HeadError, match="cannot read texture image"):
        load_head(synth_path, texture=bad)
    with pytest.raises(HeadError, match="up must be a non-zero 3-vector"):
        load_head(synth_path, up=(0, 0, 0))
    image = np.zeros((4, 4, 3), np.uint8)
    image[0] = 255
    head = load_head(synth_path, texture=image, flip_texture_v=True)
    assert head.part("Face").texture[-1].max() == 255  # flipped: the white row is last


@pytest.mark.realdata
def test_reference_heads(data_dir):
    path, options = resolve_head("lee-perry-smith")
    assert path.name == "LeePerrySmith.glb" and options["flip_texture_v"]
    lps = load_head("lee-perry-smith")
    # 8,844 points when every coincident vertex is welded; 56 vertices of the closed eyelids and an
    # ear fold that share their UV with their twin stay apart
    assert lps.n_vertices == 9279 and lps.n_welded == 8900
    assert lps.parts[0].texture.shape == (1024, 1024, 3)
    ict = load_head("ict-facekit")
    assert ict.n_welded == 26719  # the OBJ's own vertex count: lips and seams kept apart
    roles = ict.roles
    assert roles["M_Face"] == "skin" and roles["M_IrisLeft"] == "eyes"
    # upper teeth are OBJ vertices 17039-19246, lower 19247-21450 (README)
    upper = ict.weld[ict.offsets[ict.part_names.index("M_Teeth:upper")] :][
        : ict.part("M_Teeth:upper").n_vertices
    ]
    lower_part = ict.part("M_Teeth:lower")
    lower = ict.weld[ict.offsets[ict.part_names.index("M_Teeth:lower")] :][: lower_part.n_vertices]
    assert upper.min() == 17039 and upper.max() == 19246
    assert lower.min() == 19247 and lower.max() == 21450
    assert {"M_GumsTongue:upper", "M_GumsTongue:lower", "M_GumsTongue:tongue"} <= set(roles)
