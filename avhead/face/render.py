"""Offscreen rendering of heads with pyrender (EGL), and Candide-3 wireframe overlays.

:class:`HeadRenderer` builds one pyrender scene per head: one textured (or coloured) mesh per
visible part, a key and a fill light from the camera's side, ambient light, and a perspective
camera placed explicitly (:class:`Camera`, :func:`face_camera` frames the face from the
calibration). Each :meth:`HeadRenderer.render` call may pass new vertex positions: the vertex
buffers already on the GPU are overwritten in place (``glBufferSubData``; no new pyrender Mesh
per frame), with normals recomputed on the welded surface so that UV seams stay smooth.

Reading frames back: pyrender's own read resolves and reads the depth buffer as floats and
linearises it, then reads the colour; here only the colour is read, as RGB bytes (the
encoder's input format). :meth:`HeadRenderer.render_sequence` renders an animation: when the
renderer knows which vertices move (``dynamic``), each frame after the first is rasterised and
read only inside the screen rectangle that the moving triangles cover in this frame or the
previous one (``glScissor``); outside it the previous frame's pixels are the new frame's. On
Mesa's software rasteriser, where the fragment work and the read dominate, that is several
times faster, and the frames are the same pixels as a full render of each frame
(``tests/avhead/test_render_sequence.py``).

:func:`draw_wireframe` draws Candide-3's edges (and optionally its vertices as dots) projected
with the same camera over any frame, for diagnostics and for the calibration tool.

pyrender is imported lazily; ``PYOPENGL_PLATFORM`` defaults to ``egl`` and ``np.infty`` is
restored for pyrender 0.1.45 under numpy 2.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import threading
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from avhead.errors import RenderError
from avhead.face.head import Head
from avhead.validation import check_int, check_option

__all__ = [
    "Camera",
    "face_camera",
    "head_camera",
    "project",
    "HeadRenderer",
    "import_renderer_in_background",
    "draw_wireframe",
    "HIDDEN_PARTS",
]

#: Parts not drawn by default: overlay meshes made for special shaders (ICT's eye occlusion,
#: eye blend and tear film meshes render as grey shells with a plain material).
HIDDEN_PARTS = r"occlusion|eye_?blend|lacrimal|tear|lash"


#: Pixels added on every side of the screen rectangle of the moving triangles
#: (:meth:`HeadRenderer.render_sequence`).
BOX_MARGIN = 3

# Multisample count of the framebuffer pyrender creates next (it hard-codes 4).
_MSAA = {"samples": 4, "patched": False}


_IMPORT_LOCK = threading.Lock()


def import_renderer_in_background() -> threading.Thread:
    """Start importing pyrender (about 1 s, most of it trimesh, which pyrender's scene graph
    imports) in a daemon thread, so that a command can read its speech, run the inversion and
    load the rig meanwhile; :class:`HeadRenderer` then finds it imported (or waits for it).
    An import error is not raised here: the renderer raises it when it is created.

    Returns
    -------
    threading.Thread
        The started thread.
    """

    def work() -> None:
        with contextlib.suppress(RenderError):  # raised again by the first HeadRenderer
            _import_pyrender()

    thread = threading.Thread(target=work, name="avhead-import-pyrender", daemon=True)
    thread.start()
    return thread


def _import_pyrender():
    with _IMPORT_LOCK:
        return _import_pyrender_once()


def _import_pyrender_once():
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    if not hasattr(np, "infty"):
        np.inf = np.inf  # pyrender 0.1.45 uses np.infty, removed in numpy 2
    try:
        import pyrender
        import pyrender.renderer
    except Exception as exc:  # ImportError, or OpenGL platform errors
        raise RenderError(f"cannot import pyrender (PYOPENGL_PLATFORM=egl): {exc}") from exc
    if not _MSAA["patched"]:
        # pyrender 0.1.45 always renders with 4x MSAA, which costs Mesa's software rasteriser
        # about 3x the time of a plain framebuffer: make the sample count selectable.
        original = pyrender.renderer.glRenderbufferStorageMultisample

        def storage(target, _samples, internal_format, width, height):
            return original(target, _MSAA["samples"], internal_format, width, height)

        pyrender.renderer.glRenderbufferStorageMultisample = storage
        _patch_egl_delete()
        _MSAA["patched"] = True
    return pyrender


def _patch_egl_delete() -> None:
    """pyrender's EGL platform calls ``eglTerminate`` when a renderer is deleted; the EGL
    display is shared by every renderer of the process, so that kills the other renderers'
    contexts (EGL_BAD_DISPLAY). Destroy only the renderer's own context instead."""
    try:
        from pyrender.platforms import egl
    except Exception:  # another platform (OSMesa, pyglet): nothing to patch
        return

    def delete_context(self):
        from OpenGL.EGL import EGL_NO_CONTEXT, EGL_NO_SURFACE, eglDestroyContext, eglMakeCurrent

        if self._egl_display is not None and self._egl_context is not None:
            eglMakeCurrent(self._egl_display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT)
            eglDestroyContext(self._egl_display, self._egl_context)
        self._egl_context = None
        self._egl_display = None

    egl.EGLPlatform.delete_context = delete_context


@dataclass(frozen=True)
class Camera:
    """A perspective camera: ``eye`` looking at ``target`` with ``up``; vertical field of view.

    Parameters
    ----------
    eye : tuple of float
        Camera position, in world (head) units.
    target : tuple of float
        The point looked at.
    up : tuple of float
        Up direction; default +y.
    yfov : float
        Vertical field of view, in radians; default 20 degrees.
    """

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    yfov: float = math.radians(20.0)

    @property
    def pose(self) -> np.ndarray:
        """Camera-to-world 4x4 matrix (OpenGL: the camera looks down its -z axis)."""
        eye, target, up = (np.asarray(a, dtype=float) for a in (self.eye, self.target, self.up))
        back = eye - target
        if np.linalg.norm(back) < 1e-12:
            raise RenderError("camera eye and target coincide")
        back /= np.linalg.norm(back)
        right = np.cross(up, back)
        if np.linalg.norm(right) < 1e-9:
            raise RenderError("camera up is parallel to the viewing direction")
        right /= np.linalg.norm(right)
        true_up = np.cross(back, right)
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, true_up, back, eye
        return pose

    def focal(self, height: int) -> float:
        """Focal length in pixels for an image ``height`` pixels tall."""
        return 0.5 * height / math.tan(0.5 * self.yfov)


def project(points: np.ndarray, camera: Camera, size: tuple[int, int]) -> np.ndarray:
    """Pixel coordinates (x right, y down) of world points, shape ``(..., 2)``.

    The same projection as the renderer's: pinhole at the image centre.

    Parameters
    ----------
    points : ndarray, shape (..., 3)
        World points.
    camera : Camera
        The camera.
    size : (width, height)
        Image size, in pixels.

    Returns
    -------
    ndarray, shape (..., 2)
        Pixel coordinates.

    Raises
    ------
    RenderError
        If the camera's eye and target coincide or its up is along the viewing direction.
    """
    width, height = size
    pose = camera.pose
    p = (np.asarray(points, dtype=float) - pose[:3, 3]) @ pose[:3, :3]
    z = np.where(-p[..., 2] > 1e-12, -p[..., 2], 1e-12)
    f = camera.focal(height)
    out = np.empty((*p.shape[:-1], 2))
    out[..., 0] = 0.5 * width + f * p[..., 0] / z
    out[..., 1] = 0.5 * height - f * p[..., 1] / z
    return out


def face_camera(
    calibration,
    candide,
    *,
    aspect: float = 4 / 3,
    fill: float = 0.62,
    yfov: float = math.radians(20.0),
) -> Camera:
    """A camera facing Candide-3's front, framing the face (``fill`` of the image height).

    Parameters
    ----------
    calibration : Calibration
        Places Candide-3 on the head.
    candide : Candide
        The face model.
    aspect : float
        Image width over height; default 4/3.
    fill : float
        Fraction of the image height the face fills; default 0.62.
    yfov : float
        Vertical field of view, in radians; default 20 degrees.

    Returns
    -------
    Camera
        The camera.
    """
    from avhead.face.calibration import candide_vertices

    points = candide_vertices(calibration, candide)
    rot = calibration.pose.matrix
    forward, up = rot[:, 2], rot[:, 1]
    height = float(np.ptp(points @ up))
    width = float(np.ptp(points @ rot[:, 0]))
    center = points.mean(0) - 0.05 * height * up
    half = 0.5 * max(height, width / aspect) / fill
    distance = half / math.tan(0.5 * yfov) + float(np.ptp(points @ forward))
    eye = center + distance * forward
    return Camera(eye=tuple(eye), target=tuple(center), up=tuple(up), yfov=yfov)


def head_camera(head: Head, *, aspect: float = 4 / 3, yfov: float = math.radians(20.0)) -> Camera:
    """A camera looking at the skin's bounding box along -z (from +z), +y up.

    Parameters
    ----------
    head : Head
        The head.
    aspect : float
        Image width over height; default 4/3.
    yfov : float
        Vertical field of view, in radians; default 20 degrees.

    Returns
    -------
    Camera
        The camera.
    """
    points = head.vertices[head.role_mask("skin")]
    lo, hi = points.min(0), points.max(0)
    center = 0.5 * (lo + hi)
    half = 0.55 * max(hi[1] - lo[1], (hi[0] - lo[0]) / aspect)
    distance = half / math.tan(0.5 * yfov) + 0.5 * (hi[2] - lo[2])
    return Camera(eye=(center[0], center[1], center[2] + distance), target=tuple(center), yfov=yfov)


class _Normals:
    """Per-frame vertex normals on the welded surface through one sparse product.

    With ``dynamic`` (stacked vertices that may move), only the triangles touching them are
    recomputed; the other triangles' contribution is kept from the rest pose.
    """

    def __init__(self, head: Head, dynamic: np.ndarray | None = None):
        import scipy.sparse as sp

        faces = head.welded_faces
        self.faces = head.faces
        self.weld = head.weld
        self.rest = head.vertices
        self._all = self._build(sp, faces, np.arange(len(faces)), head.n_welded)
        self._partial = None
        if dynamic is not None:
            moving_w = np.zeros(head.n_welded, dtype=bool)
            moving_w[head.weld[np.asarray(dynamic, dtype=bool)]] = True
            touched = np.nonzero(moving_w[faces].any(1))[0]
            affected_w = np.zeros(head.n_welded, dtype=bool)
            affected_w[faces[touched].ravel()] = True
            stacked = np.nonzero(affected_w[head.weld])[0]
            rest_face_n = self._face_normals(self.rest, self.faces)
            static = np.setdiff1d(np.arange(len(faces)), touched)
            base = self._build(sp, faces, static, head.n_welded) @ rest_face_n[static]
            inc = self._build(sp, faces, touched, head.n_welded)
            self._partial = (touched, stacked, base, inc)
        self._rest_normals = self._normalise(
            (self._all @ self._face_normals(self.rest, self.faces))[self.weld]
        )

    @staticmethod
    def _build(sp, faces, which, n_welded):
        rows = faces[which].ravel()
        cols = np.repeat(np.arange(len(which)), 3)
        return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_welded, len(which)))

    @staticmethod
    def _face_normals(vertices, faces):
        tri = vertices[faces]
        return np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])

    @staticmethod
    def _normalise(n):
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)

    def __call__(self, vertices: np.ndarray) -> np.ndarray:
        if self._partial is None:
            welded = self._all @ self._face_normals(vertices, self.faces)
            return self._normalise(welded[self.weld])
        touched, stacked, base, inc = self._partial
        welded = base + inc @ self._face_normals(vertices, self.faces[touched])
        out = self._rest_normals.copy()
        out[stacked] = self._normalise(welded[self.weld[stacked]])
        return out


class HeadRenderer:
    """Render a head offscreen; pass new vertex positions per frame to animate it.

    >>> with HeadRenderer(head, size=(320, 240), camera=cam) as r:
    ...     frame = r.render(vertices)     # (240, 320, 3) uint8

    Parameters
    ----------
    head : Head
    size : (width, height)
    camera : Camera, optional
        Default :func:`head_camera`.
    background : (3,) float
        Background colour, RGB 0-1.
    hidden : str
        Regular expression of part names not to draw (default :data:`HIDDEN_PARTS`).
    ambient : float
        Ambient light intensity (0-1); default 0.35.
    antialias : int
        Multisample anti-aliasing samples (0 = off, 4 = pyrender's default). On Mesa's software
        rasteriser 4x MSAA costs about three times the rendering time.
    vertex_colors : ndarray, shape (n_vertices, 4), optional
        RGBA multipliers of the lit colour per stacked vertex
        (:func:`avhead.face.shading.mouth_shading`).
    skin_color : (3,) or (4,) float, optional
        Base colour for skin parts that have no texture (default: the file's material colour).
    dynamic : ndarray of bool, shape (n_vertices,), optional
        The vertices that may move; normals are then recomputed near them only (the rest keep
        their rest-pose normals), which saves most of the per-frame normal cost for mouth units.

    Raises
    ------
    RenderError
        If the size, ``antialias`` or ``dynamic`` is invalid, or offscreen rendering is not
        available.
    """

    def __init__(
        self,
        head: Head,
        *,
        size: tuple[int, int] = (640, 480),
        camera: Camera | None = None,
        background: Sequence[float] = (0.32, 0.34, 0.38),
        hidden: str | None = HIDDEN_PARTS,
        ambient: float = 0.35,
        antialias: int = 0,
        vertex_colors: np.ndarray | None = None,
        skin_color: Sequence[float] | None = None,
        dynamic: np.ndarray | None = None,
    ):
        width, height = (int(size[0]), int(size[1]))
        check_int("render width", width, minimum=1, error=RenderError)
        check_int("render height", height, minimum=1, error=RenderError)
        check_option("antialias (samples)", antialias, (0, 2, 4, 8), error=RenderError)
        self.antialias = int(antialias)
        pyrender = _import_pyrender()
        from avhead.face.head import warn_if_untextured

        warn_if_untextured(head)  # once per head: an untextured head renders in a flat colour
        self.head = head
        self.size = (width, height)
        self.camera = camera or head_camera(head, aspect=width / height)
        if dynamic is not None and np.shape(dynamic) != (head.n_vertices,):
            raise RenderError(
                f"dynamic must be a mask of shape {(head.n_vertices,)}, got {np.shape(dynamic)}"
            )
        self._normals = _Normals(head, dynamic)
        self._box_vertices = self._changing_vertices(head, dynamic)
        self._static = None if dynamic is None else np.flatnonzero(~np.asarray(dynamic, bool))
        self._hidden = re.compile(hidden, re.IGNORECASE) if hidden else None
        self.scene = pyrender.Scene(bg_color=[*background[:3], 1.0], ambient_light=[ambient] * 3)
        self._parts = []  # (part index, primitive, slice, texcoords, colours)
        self._nodes = []  # their scene nodes, in the head's part order
        normals = self._normals(head.vertices)
        if vertex_colors is not None:
            vertex_colors = np.asarray(vertex_colors, dtype=np.float32)
            if vertex_colors.shape != (head.n_vertices, 4):
                raise RenderError(
                    f"vertex_colors must have shape {(head.n_vertices, 4)}, "
                    f"got {vertex_colors.shape}"
                )
        self._skin_color = None if skin_color is None else tuple(float(c) for c in skin_color)
        for k, part in enumerate(head.parts):
            if self._hidden is not None and self._hidden.search(part.name):
                continue
            sl = slice(int(head.offsets[k]), int(head.offsets[k + 1]))
            material = self._material(
                pyrender, part, self._skin_color, double_sided=part.material == "generated"
            )
            texcoord = part.uv if part.texture is not None and part.uv is not None else None
            colors = None if vertex_colors is None else vertex_colors[sl]
            primitive = pyrender.Primitive(
                positions=part.vertices.astype(np.float32),
                normals=normals[sl].astype(np.float32),
                texcoord_0=None if texcoord is None else texcoord.astype(np.float32),
                color_0=colors,
                indices=part.faces.astype(np.uint32),
                material=material,
            )
            node = self.scene.add(pyrender.Mesh(primitives=[primitive], name=part.name))
            self._parts.append((k, primitive, sl, texcoord, colors))
            self._nodes.append(node)
        cam = pyrender.PerspectiveCamera(yfov=self.camera.yfov, aspectRatio=width / height)
        pose = self.camera.pose
        self._camera_node = self.scene.add(cam, pose=pose)
        self._add_lights(pyrender, pose)
        try:
            self._renderer = pyrender.OffscreenRenderer(width, height)
        except Exception as exc:
            raise RenderError(
                f"cannot create a {width}x{height} offscreen OpenGL context (EGL): {exc}"
            ) from exc
        # Read back the colour only, as RGB (pyrender also reads and linearises the depth).
        self._read_box: tuple[int, int, int, int] | None = None
        self._renderer._renderer._read_main_framebuffer = self._read_color
        # Draw the parts in a fixed order (pyrender iterates over a set of nodes, whose order
        # changes from one process to the next: overlapping parts then differ between runs).
        self._renderer._renderer._sorted_mesh_nodes = self._sorted_mesh_nodes
        self._uploaded = False
        self._buffer_data: dict[int, np.ndarray] = {}  # what the vertex buffers hold

    def _sorted_mesh_nodes(self, scene):
        """pyrender's drawing order (opaque parts, then transparent ones, each farthest first)
        with the head's part order, not a set's, deciding between equally distant parts."""
        cam_loc = scene.get_pose(scene.main_camera_node)[:3, 3]

        def distance(node):
            return -float(np.linalg.norm(scene.get_pose(node)[:3, 3] - cam_loc))

        solid = sorted((n for n in self._nodes if not n.mesh.is_transparent), key=distance)
        transparent = sorted((n for n in self._nodes if n.mesh.is_transparent), key=distance)
        return solid + transparent

    def _changing_vertices(self, head: Head, dynamic) -> np.ndarray | None:
        """Stacked vertices of every triangle whose pixels can change when ``dynamic`` vertices
        move (their normals' neighbourhood included); ``None``: anything can change."""
        if dynamic is None:
            return None
        changing = np.asarray(dynamic, dtype=bool).copy()
        if self._normals._partial is not None:
            changing[self._normals._partial[1]] = True  # vertices whose normals are recomputed
        faces = head.faces
        return np.unique(faces[changing[faces].any(1)].ravel())

    @staticmethod
    def _material(pyrender, part, skin_color=None, double_sided=False):
        color = list(part.color)
        plain_skin = part.role == "skin" and part.texture is None and part.material != "generated"
        if skin_color is not None and plain_skin:
            color = [*skin_color[:3], skin_color[3] if len(skin_color) > 3 else 1.0]
        kwargs = {
            "metallicFactor": 0.0,
            "roughnessFactor": 0.75,
            "doubleSided": double_sided,
            "baseColorFactor": color,
        }
        if part.texture is not None and part.uv is not None:
            channels = "RGBA" if part.texture.shape[2] == 4 else "RGB"
            kwargs["baseColorTexture"] = pyrender.Texture(
                source=part.texture, source_channels=channels
            )
            kwargs["baseColorFactor"] = [1.0, 1.0, 1.0, 1.0]
        if re.search(r"teeth|tooth|sclera|gum|tongue", part.name, re.IGNORECASE):
            kwargs["roughnessFactor"] = 0.45
        return pyrender.MetallicRoughnessMaterial(**kwargs)

    def _add_lights(self, pyrender, camera_pose: np.ndarray) -> None:
        def offset_pose(yaw, pitch):
            c, s = math.cos(yaw), math.sin(yaw)
            r_y = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
            c, s = math.cos(pitch), math.sin(pitch)
            r_x = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
            pose = camera_pose.copy()
            pose[:3, :3] = camera_pose[:3, :3] @ r_y @ r_x
            return pose

        self.scene.add(pyrender.DirectionalLight(intensity=2.6), pose=offset_pose(-0.45, 0.35))
        self.scene.add(pyrender.DirectionalLight(intensity=1.2), pose=offset_pose(0.6, -0.1))

    def set_camera(self, camera: Camera) -> None:
        self.camera = camera
        self.scene.set_pose(self._camera_node, pose=camera.pose)

    def _update_buffers(self, vertices: np.ndarray) -> None:
        """Write new positions and normals into the vertex buffers on the GPU: the first time
        whole, then only the span of rows that changed since (positions or normals)."""
        from OpenGL.GL import GL_ARRAY_BUFFER, glBindBuffer, glBufferSubData

        normals = self._normals(vertices)
        self._renderer._platform.make_current()
        try:
            for i, (_k, primitive, sl, texcoord, colors) in enumerate(self._parts):
                pos = vertices[sl].astype(np.float32)
                nor = normals[sl].astype(np.float32)
                data = self._buffer_data.get(i)
                glBindBuffer(GL_ARRAY_BUFFER, primitive._buffers[0])
                if data is None:
                    columns = [pos, nor]
                    if texcoord is not None:
                        columns.append(texcoord)
                    if colors is not None:
                        columns.append(colors)
                    data = np.ascontiguousarray(np.hstack(columns), dtype=np.float32)
                    self._buffer_data[i] = data
                    glBufferSubData(GL_ARRAY_BUFFER, 0, data.nbytes, data)
                    continue
                changed = np.flatnonzero(
                    np.any(data[:, 0:3] != pos, axis=1) | np.any(data[:, 3:6] != nor, axis=1)
                )
                if changed.size == 0:
                    continue
                lo, hi = int(changed[0]), int(changed[-1]) + 1
                data[lo:hi, 0:3] = pos[lo:hi]
                data[lo:hi, 3:6] = nor[lo:hi]
                row = data.shape[1] * data.itemsize
                glBufferSubData(GL_ARRAY_BUFFER, lo * row, (hi - lo) * row, data[lo:hi])
            glBindBuffer(GL_ARRAY_BUFFER, 0)
        finally:
            self._renderer._platform.make_uncurrent()

    def _check_vertices(self, vertices) -> np.ndarray:
        vertices = np.asarray(vertices, dtype=float)
        if vertices.shape != (self.head.n_vertices, 3):
            raise RenderError(
                f"expected vertices of shape {(self.head.n_vertices, 3)}, got {vertices.shape}"
            )
        return vertices

    def render(self, vertices: np.ndarray | None = None) -> np.ndarray:
        """An RGB frame ``(height, width, 3)`` uint8; ``vertices`` ``(n_vertices, 3)`` replace
        the head's stacked vertex positions for this and later frames."""
        if vertices is not None:
            vertices = self._check_vertices(vertices)
            if not self._uploaded:
                self._render()  # the first render uploads the buffers
            self._update_buffers(vertices)
        return self._render()

    def render_sequence(self, vertices: Iterable[np.ndarray]) -> Iterator[np.ndarray]:
        """RGB frames ``(height, width, 3)`` uint8, one per array of vertex positions.

        The same pixels as :meth:`render` of each array in turn. With ``dynamic`` given, a
        frame after the first is rasterised and read only inside the rectangle that the
        triangles near the moving vertices cover in it or in the frame before (plus a margin
        of :data:`BOX_MARGIN` pixels); the rest is the previous frame's. Each frame yielded
        is a new array (the caller may keep it, e.g. hand it to an encoder thread).
        """
        previous = None
        previous_px = None
        previous_static = None
        camera = self.camera
        for v in vertices:
            v = self._check_vertices(v)
            if not self._uploaded:
                self._render()
            self._update_buffers(v)
            px = None
            if self._box_vertices is not None and self.camera is camera:
                px = project(v[self._box_vertices], camera, self.size)
            static = None if self._static is None else v[self._static]
            whole = (
                previous is None
                or px is None
                or previous_px is None
                or not np.array_equal(static, previous_static)  # a "static" vertex moved
            )
            if whole:
                frame = self._render()
            else:
                box = self._box(np.concatenate([px, previous_px]))
                frame = previous.copy()
                if box is not None:
                    x, y, w, h = box
                    top = self.size[1] - y - h
                    frame[top : top + h, x : x + w] = self._render(box)
            previous, previous_px, previous_static = frame, px, static
            yield frame

    def _box(self, px: np.ndarray) -> tuple[int, int, int, int] | None:
        """``(x, y, w, h)`` in OpenGL window coordinates (y up) around image points, clipped."""
        width, height = self.size
        if len(px) == 0:
            return None
        if not np.all(np.isfinite(px)):
            return (0, 0, width, height)
        x0 = max(0, math.floor(px[:, 0].min()) - BOX_MARGIN)
        x1 = min(width, math.ceil(px[:, 0].max()) + BOX_MARGIN + 1)
        r0 = max(0, math.floor(px[:, 1].min()) - BOX_MARGIN)  # image rows, y down
        r1 = min(height, math.ceil(px[:, 1].max()) + BOX_MARGIN + 1)
        if x1 <= x0 or r1 <= r0:
            return None
        return (x0, height - r1, x1 - x0, r1 - r0)

    def _render(self, box: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Render; the colour of the whole frame, or of ``box`` (x, y, w, h; y up) only."""
        from OpenGL import GL

        _MSAA["samples"] = self.antialias  # read when the first render makes the framebuffer
        self._read_box = box
        try:
            self._renderer._platform.make_current()
            if box is None:
                GL.glDisable(GL.GL_SCISSOR_TEST)
            else:
                GL.glEnable(GL.GL_SCISSOR_TEST)
                GL.glScissor(*box)
            color, _depth = self._renderer.render(self.scene)
        except RenderError:
            raise
        except Exception as exc:
            raise RenderError(f"offscreen rendering failed: {exc}") from exc
        self._uploaded = True
        return color

    def _read_color(self, scene, flags):
        """Replaces pyrender's ``Renderer._read_main_framebuffer``: the colour buffer only
        (of ``self._read_box`` or the whole frame), as RGB bytes, top row first."""
        import ctypes

        from OpenGL import GL
        from OpenGL.raw.GL.VERSION.GL_1_0 import glReadPixels

        gl = self._renderer._renderer
        x, y, w, h = self._read_box or (0, 0, *self.size)
        if self.antialias:  # resolve the multisampled colour into the plain framebuffer
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, gl._main_fb_ms)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, gl._main_fb)
            GL.glBlitFramebuffer(
                x, y, x + w, y + h, x, y, x + w, y + h, GL.GL_COLOR_BUFFER_BIT, GL.GL_LINEAR
            )
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, gl._main_fb)
        else:  # a single-sample "multisample" framebuffer is read directly
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, gl._main_fb_ms)
        out = np.empty((h, w, 3), dtype=np.uint8)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        glReadPixels(
            x, y, w, h, GL.GL_RGB, GL.GL_UNSIGNED_BYTE, out.ctypes.data_as(ctypes.c_void_p)
        )
        return np.ascontiguousarray(out[::-1]), None

    def close(self) -> None:
        if getattr(self, "_renderer", None) is not None:
            self._renderer.delete()
            self._renderer = None

    def __enter__(self) -> HeadRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def draw_wireframe(
    image: np.ndarray,
    points: np.ndarray,
    edges: np.ndarray,
    camera: Camera,
    *,
    color: Sequence[int] = (60, 220, 255),
    thickness: int = 1,
    dots: np.ndarray | None = None,
    dot_color: Sequence[int] = (255, 30, 30),
    dot_radius: int = 2,
) -> np.ndarray:
    """Draw projected edges (and ``dots``, world points) over an RGB image; returns a copy.

    ``edges`` is ``(k, 2)`` vertex index pairs into ``points`` (e.g. the triangle edges of
    Candide-3).

    Parameters
    ----------
    image : ndarray of uint8, shape (height, width, 3)
        The RGB image.
    points : ndarray, shape (n, 3)
        World points.
    edges : ndarray of int, shape (k, 2)
        Vertex index pairs into ``points``.
    camera : Camera
        The camera the image was rendered with.
    color : sequence of int
        RGB colour of the edges.
    thickness : int
        Line thickness, in pixels; default 1.
    dots : ndarray, shape (m, 3), optional
        World points drawn as dots.
    dot_color : sequence of int
        RGB colour of the dots.
    dot_radius : int
        Radius of the dots, in pixels; default 2.

    Returns
    -------
    ndarray of uint8, shape (height, width, 3)
        The drawn copy.
    """
    import cv2

    out = np.ascontiguousarray(np.array(image, dtype=np.uint8, copy=True))
    size = (out.shape[1], out.shape[0])
    px = project(points, camera, size)
    shift = 4
    scale = 1 << shift
    pts = np.round(px * scale).astype(np.int64)
    for a, b in np.asarray(edges, dtype=int):
        cv2.line(
            out,
            tuple(pts[a]),
            tuple(pts[b]),
            tuple(int(c) for c in color),
            thickness,
            cv2.LINE_AA,
            shift,
        )
    if dots is not None and len(dots):
        dpx = np.round(project(dots, camera, size) * scale).astype(np.int64)
        for p in dpx:
            cv2.circle(
                out,
                tuple(p),
                dot_radius * scale,
                tuple(int(c) for c in dot_color),
                -1,
                cv2.LINE_AA,
                shift,
            )
    return out


def triangle_edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges of a triangle list, shape ``(k, 2)``."""
    faces = np.asarray(faces, dtype=int)
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
    return np.unique(edges, axis=0)
