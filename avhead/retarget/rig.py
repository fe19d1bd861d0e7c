"""The rig: a head, its calibration and the precomputed sparse operator from Candide-3 to it.

``build_rig(head, calibration)`` runs the mouth preparation (:mod:`avhead.face.mouth`), the
projection (:mod:`avhead.retarget.projection`) and the interpolation rules
(:mod:`avhead.retarget.weights`) once; a frame then costs one sparse product::

    vertices = rig.rest + rig.operator @ (candide_vertices - rig.candide_rest)

The rig file (``.npz``, written atomically) holds the calibration JSON, the operator (CSR
arrays), the control points, the projection report and a fingerprint of the prepared head; the
head itself is re-read from its file (or reference name) and re-prepared on load, which is
deterministic, and the fingerprint must match.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from avhead._atomic import atomic_path
from avhead.candide import MOUTH_UNITS, Candide, load_candide
from avhead.errors import CalibrationError, ConfigError
from avhead.face.calibration import Calibration, candide_vertices
from avhead.face.head import Head, load_head

__all__ = ["RIG_FORMAT", "RIG_VERSION", "Rig", "build_rig", "load_rig", "prepare_head"]

_log = logging.getLogger(__name__)

RIG_FORMAT = "avhead-rig"
RIG_VERSION = 1


@dataclass(frozen=True, eq=False)
class Rig:
    """A retargeted head: ``deform`` maps Candide-3 vertices (or unit values) to head vertices.

    Parameters
    ----------
    head : Head
        The prepared head (mouth refined / cut / closed when needed).
    calibration : Calibration
        Places Candide-3 on the head.
    candide : Candide
        The face model.
    operator : scipy.sparse.csr_matrix, shape (head.n_vertices, candide.n_vertices)
        Head vertices as linear combinations of Candide-3's vertices.
    control : ndarray of int, shape (n_candide,)
        Welded head vertex of each control point, -1 if none.
    region : ndarray of int8, shape (n_welded,)
        The rule driving each welded vertex (``REGION_*``).
    report : dict
        JSON-ready account of the rig's construction.
    """

    head: Head  # the prepared head (mouth refined / cut / closed when needed)
    calibration: Calibration
    candide: Candide
    operator: object  # scipy.sparse.csr_matrix, (head.n_vertices, candide.n_vertices)
    control: np.ndarray  # (n_candide,) welded head vertex of each control point, -1 if none
    region: np.ndarray  # (n_welded,) int8, the rule driving each welded vertex (REGION_*)
    report: dict = field(default_factory=dict)

    @cached_property
    def rest(self) -> np.ndarray:
        """The head's rest vertices (stacked), shape ``(n_vertices, 3)``."""
        return self.head.vertices

    @cached_property
    def candide_rest(self) -> np.ndarray:
        """Candide-3 on the head at rest (σ applied, α = 0), shape ``(n_candide, 3)``."""
        return candide_vertices(self.calibration, self.candide)

    def unit_basis(self, names: Sequence[str] = MOUTH_UNITS) -> np.ndarray:
        """Candide-3 displacements per unit value in head coordinates, ``(n_candide, 3, k)``."""
        key = tuple(names)
        cache = self.__dict__.setdefault("_basis_cache", {})
        if key not in cache:
            local = self.candide.basis(list(names))  # (V, 3, k)
            pose = self.calibration.pose
            cache[key] = pose.scale * np.einsum("ij,vjk->vik", pose.matrix, local)
        return cache[key]

    def deform(self, candide_points: np.ndarray) -> np.ndarray:
        """Head vertices for Candide-3 vertices ``(n_candide, 3)`` in head coordinates."""
        candide_points = np.asarray(candide_points, dtype=float)
        if candide_points.shape != self.candide_rest.shape:
            raise ConfigError(
                f"expected Candide-3 vertices of shape {self.candide_rest.shape}, "
                f"got {candide_points.shape}"
            )
        return self.rest + self.operator @ (candide_points - self.candide_rest)

    def displacement(self, values: np.ndarray, names: Sequence[str] = MOUTH_UNITS) -> np.ndarray:
        """Head displacements for one frame of unit values ``(k,)``, shape ``(n_vertices, 3)``."""
        values = np.asarray(values, dtype=float)
        basis = self.unit_basis(names)
        if values.shape != (basis.shape[2],):
            raise ConfigError(
                f"expected {basis.shape[2]} unit values ({', '.join(names)}), got {values.shape}"
            )
        return self.operator @ (basis @ values)

    def deform_units(self, values: np.ndarray, names: Sequence[str] = MOUTH_UNITS) -> np.ndarray:
        """Head vertices for one frame of unit values ``(k,)`` (e.g. the 4 mouth units)."""
        return self.rest + self.displacement(values, names)

    @property
    def fingerprint(self) -> str:
        return _fingerprint(self.head)

    def save(self, path: str | Path) -> Path:
        """Write the rig file (npz) atomically."""
        op = self.operator.tocsr()
        meta = {
            "format": RIG_FORMAT,
            "version": RIG_VERSION,
            "head_fingerprint": self.fingerprint,
            "n_vertices": int(self.head.n_vertices),
            "candide_sha256": hashlib.sha256(
                np.ascontiguousarray(self.candide.vertices).tobytes()
            ).hexdigest(),
            "report": self.report,
        }
        path = Path(path)
        with atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(
                fh,
                meta=np.array(json.dumps(meta)),
                calibration=np.array(self.calibration.to_json()),
                data=op.data,
                indices=op.indices,
                indptr=op.indptr,
                shape=np.array(op.shape),
                control=self.control,
                region=self.region,
            )
        return path


def _fingerprint(head: Head) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(np.round(head.vertices, 9)).tobytes())
    h.update(np.ascontiguousarray(head.faces).tobytes())
    h.update(np.ascontiguousarray(head.weld).tobytes())
    return h.hexdigest()[:32]


def prepare_head(head: Head, calibration: Calibration, candide: Candide) -> tuple[Head, dict]:
    """Apply the calibration's roles and prepare the mouth.

    See :func:`avhead.face.mouth.prepare_mouth`.

    Parameters
    ----------
    head : Head
        The loaded head.
    calibration : Calibration
        Its roles and ``cut_mouth`` option are applied.
    candide : Candide
        The face model.

    Returns
    -------
    head : Head
        The prepared head.
    report : dict
        What the mouth preparation did.

    Raises
    ------
    CalibrationError
        If the calibration names parts the head does not have.
    """
    from avhead.face.mouth import prepare_mouth

    roles = dict(calibration.roles)
    unknown = [n for n in roles if n not in head.part_names]
    if unknown:
        raise CalibrationError(
            f"calibration for {calibration.head!r} names parts the head {head.source!r} does "
            f"not have: {', '.join(unknown)} (parts: {', '.join(head.part_names)})"
        )
    head = head.with_roles(roles) if roles else head
    points = candide_vertices(calibration, candide)
    rot = calibration.pose.matrix
    return prepare_mouth(
        head, points, up=rot[:, 1], forward=rot[:, 2], mode=str(calibration.options["cut_mouth"])
    )


def build_rig(
    head: Head,
    calibration: Calibration,
    *,
    candide: Candide | None = None,
    interpolation: str | None = None,
) -> Rig:
    """Precompute the operator from Candide-3 to ``head`` for ``calibration``.

    ``interpolation`` overrides the calibration's ``interpolation`` option ("barycentric" or
    "paper").

    Parameters
    ----------
    head : Head
        The loaded head.
    calibration : Calibration
        Places Candide-3 on the head.
    candide : Candide, optional
        The face model; default Candide-3 from the data folder.
    interpolation : {"barycentric", "paper"}, optional
        Overrides the calibration's option.

    Returns
    -------
    Rig
        The rig (on the prepared head).

    Raises
    ------
    CalibrationError
        If the calibration does not fit the head.
    """
    from avhead.retarget.operator import build_operator

    t0 = time.perf_counter()
    candide = candide or load_candide()
    if interpolation is not None:
        calibration = calibration.with_options(interpolation=interpolation)
    if calibration.head_sha256 and head.sha256 and calibration.head_sha256 != head.sha256:
        _log.warning(
            "calibration %s was made for a head file with another content (sha256 %s..., "
            "this head %s...)",
            calibration.head,
            calibration.head_sha256[:8],
            head.sha256[:8],
        )
    prepared, mouth_report = prepare_head(head, calibration, candide)
    operator, control, region, report = build_operator(prepared, calibration, candide)
    report["mouth"] = mouth_report
    report["setup_seconds"] = round(time.perf_counter() - t0, 3)
    _log.info("rig for %s built in %.2f s", head.source, report["setup_seconds"])
    return Rig(
        head=prepared,
        calibration=calibration,
        candide=candide,
        operator=operator,
        control=control,
        region=region,
        report=report,
    )


def load_rig(path: str | Path, *, head: Head | None = None, candide: Candide | None = None) -> Rig:
    """Read a rig file; the head is loaded from the calibration's ``head`` unless given.

    Parameters
    ----------
    path : str or Path
        The rig file.
    head : Head, optional
        The loaded head; default the calibration's ``head``.
    candide : Candide, optional
        The face model; default Candide-3 from the data folder.

    Returns
    -------
    Rig
        The rig.

    Raises
    ------
    CalibrationError
        If the file cannot be read, has another format or version, or does not match the head.
    """
    import zipfile

    import scipy.sparse as sp

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            cal_text = str(data["calibration"])
            arrays = {
                k: data[k] for k in ("data", "indices", "indptr", "shape", "control", "region")
            }
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise CalibrationError(f"cannot read rig file {path}: {exc}") from exc
    if meta.get("format") != RIG_FORMAT:
        raise CalibrationError(
            f"{path}: expected format {RIG_FORMAT!r}, got {meta.get('format')!r}"
        )
    if meta.get("version") != RIG_VERSION:
        raise CalibrationError(
            f"{path}: rig format version {meta.get('version')!r} is not supported "
            f"(this avhead reads version {RIG_VERSION})"
        )
    calibration = Calibration.from_dict(json.loads(cal_text), source=str(path))
    candide = candide or load_candide()
    head = head or load_head(calibration.head)
    prepared, _ = prepare_head(head, calibration, candide)
    if _fingerprint(prepared) != meta.get("head_fingerprint"):
        raise CalibrationError(
            f"{path}: the rig was built for another head geometry than {head.source!r} "
            f"(fingerprint {meta.get('head_fingerprint')!r}, this head {_fingerprint(prepared)!r})"
        )
    shape = tuple(int(s) for s in arrays["shape"])
    if shape != (prepared.n_vertices, candide.n_vertices):
        raise CalibrationError(
            f"{path}: operator shape {shape} does not match the head "
            f"({prepared.n_vertices} vertices) and Candide-3 ({candide.n_vertices} vertices)"
        )
    if arrays["region"].shape != (prepared.n_welded,) or arrays["control"].shape != (
        candide.n_vertices,
    ):
        raise CalibrationError(
            f"{path}: the rig's vertex tables do not match the head ({prepared.n_welded} "
            "welded vertices): rebuild the rig"
        )
    operator = sp.csr_matrix((arrays["data"], arrays["indices"], arrays["indptr"]), shape=shape)
    return Rig(
        head=prepared,
        calibration=calibration,
        candide=candide,
        operator=operator,
        control=arrays["control"].astype(np.int64),
        region=arrays["region"].astype(np.int8),
        report=meta.get("report", {}),
    )
