"""One talking-head animation out to the ecosystem: ARKit weights (CSV, JSON), an animated glb
of the head, and the speech as WAV, as ``avhead animate --export`` writes them.

With ``drive="retarget"`` (the paper's rule, the default) the .glb's morph targets are the
head's retargeted Candide-3 units (``AUV11`` and, for negative values, ``AUV11_neg``), so that
its frame k is the rendered frame k; the ARKit weights come from the reference rig
(:func:`reference_solver`, ICT-FaceKit). With ``drive="blendshapes"`` the
head's own ARKit morph targets are solved for, drive the rendering, and are the .glb's targets.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from avhead._atomic import atomic_path
from avhead.candide import MOUTH_UNITS
from avhead.errors import ConfigError

__all__ = [
    "EXPORT_FORMATS",
    "export_paths",
    "unit_blendshapes",
    "reference_solver",
    "export_animation",
]

#: What ``--export`` can write, with the file each goes to (``STEM`` = the output's stem).
EXPORT_FORMATS = {
    "csv": "{stem}_arkit.csv",
    "json": "{stem}_arkit.json",
    "glb": "{stem}.glb",
    "wav": "{stem}.wav",
}


def parse_formats(text: str | None) -> tuple[str, ...]:
    """``"all"`` or a comma-separated subset of :data:`EXPORT_FORMATS`."""
    if text is None:
        return ()
    items = [t.strip().lower() for t in str(text).split(",") if t.strip()]
    if items == ["all"]:
        return tuple(EXPORT_FORMATS)
    bad = [t for t in items if t not in EXPORT_FORMATS]
    if bad or not items:
        raise ConfigError(
            f"--export expects 'all' or a comma-separated list of {', '.join(EXPORT_FORMATS)}, "
            f"got {text!r}"
        )
    return tuple(dict.fromkeys(items))


def export_paths(output, formats: Sequence[str]) -> dict[str, Path]:
    """The file of each format beside ``output`` (``talk.mp4`` -> ``talk_arkit.csv``...).

    Parameters
    ----------
    output : str or Path
        The rendered video's path.
    formats : sequence of str
        Keys of :data:`EXPORT_FORMATS`.

    Returns
    -------
    dict of str to Path
        The file of each format.
    """
    output = Path(output)
    return {f: output.with_name(EXPORT_FORMATS[f].format(stem=output.stem)) for f in formats}


def unit_blendshapes(rig, params, names: Sequence[str]):
    """The retargeted units as morph targets on ``rig.head`` and their weights per frame.

    Target ``U`` is unit U's displacement at 1, ``U_neg`` its opposite (only when some frame is
    negative), weights ``max(±u, 0)``; ``rest + Σ w_j target_j`` is exactly
    ``rig.deform_units(u)``.

    Parameters
    ----------
    rig : Rig
        The retargeting rig.
    params : ndarray, shape (n_frames, len(names))
        Unit values.
    names : sequence of str
        The Candide-3 units of ``params``.

    Returns
    -------
    shapes : Blendshapes
        The K morph targets.
    weights : ndarray, shape (n_frames, K)
        Their weights.
    """
    from avhead.retarget.arkit import Blendshapes

    params = np.asarray(params, dtype=float)
    target_names, deltas, columns = [], [], []
    k = len(names)
    for i, unit in enumerate(names):
        d = rig.displacement(np.eye(k)[i], list(names))
        target_names.append(unit)
        deltas.append(d)
        columns.append(np.maximum(params[:, i], 0.0))
        if np.any(params[:, i] < 0):
            target_names.append(f"{unit}_neg")
            deltas.append(-d)
            columns.append(np.maximum(-params[:, i], 0.0))
    return (
        Blendshapes(
            tuple(target_names), np.stack(deltas), f"retargeted units on {rig.head.source}"
        ),
        np.stack(columns, axis=1),
    )


_REFERENCE: dict[tuple, object] = {}


def reference_solver(*, smoothness: float = 0.0, units: Sequence[str] = MOUTH_UNITS):
    """The solver on the reference rig: ICT-FaceKit and its ARKit expression deltas.

    The rig uses the automatic calibration (cached). Its weights are what avhead exports for
    heads without their own blendshapes.

    Parameters
    ----------
    smoothness : float
        Temporal smoothness of the solver; default 0.
    units : sequence of str
        The Candide-3 units of the parameter sequences; default the four mouth units.

    Returns
    -------
    ArkitSolver
        The fitted solver (cached per settings).
    """
    from avhead.face.animation import get_rig
    from avhead.retarget.arkit import ArkitSolver, head_blendshapes

    key = (float(smoothness), tuple(units))
    if key not in _REFERENCE:
        rig = get_rig("ict-facekit")
        shapes = head_blendshapes(rig)
        _REFERENCE[key] = ArkitSolver(smoothness=smoothness, units=units).fit(rig, shapes)
    return _REFERENCE[key]


def _write_wav(path: Path, audio: np.ndarray, sample_rate: int) -> Path:
    import soundfile as sf

    with atomic_path(path, suffix=".wav") as tmp:
        sf.write(tmp, np.clip(np.asarray(audio, dtype=float), -1.0, 1.0), int(sample_rate),
                 subtype="PCM_16")  # fmt: skip
    return path


def export_animation(
    output,
    *,
    params,
    names: Sequence[str],
    rig,
    fps: float,
    formats: Sequence[str] = tuple(EXPORT_FORMATS),
    audio: np.ndarray | None = None,
    sample_rate: int | None = None,
    drive: str = "retarget",
    smoothness: float = 0.0,
    head_rotation: np.ndarray | None = None,
    blendshape_drive=None,
    aspect: float = 4 / 3,
) -> dict[str, Path]:
    """Write the requested exports beside ``output``; returns ``{format: path}``.

    ``head_rotation`` ``(n_frames, 3)`` (yaw, pitch, roll, radians) goes to the CSV's head
    angles. ``blendshape_drive`` reuses a :class:`avhead.retarget.arkit.BlendshapeDrive`
    already fitted for the rendering (``drive="blendshapes"``).

    Parameters
    ----------
    output : str or Path
        The rendered video's path; exports are written beside it (:func:`export_paths`).
    params : ndarray, shape (n_frames, len(names))
        Unit values, one row per video frame.
    names : sequence of str
        The Candide-3 units of ``params``.
    rig : Rig
        The retargeting rig.
    fps : float
        Frame rate, in frames per second.
    formats : sequence of str
        Keys of :data:`EXPORT_FORMATS`; default all.
    audio : ndarray, shape (n_samples,), optional
        The speech (required for ``"wav"``).
    sample_rate : int, optional
        Its sample rate, in Hz (required with ``audio``).
    drive : {"retarget", "blendshapes"}
        How the head is animated; ``"blendshapes"`` exports the head's own ARKit weights.
    smoothness : float
        Temporal smoothness of the blendshape solver; default 0.
    head_rotation : ndarray, shape (n_frames, 3), optional
        Yaw, pitch, roll in radians.
    blendshape_drive : BlendshapeDrive, optional
        An already fitted drive (with ``drive="blendshapes"``).
    aspect : float
        Width over height of the glTF camera; default 4/3.

    Returns
    -------
    dict of str to Path
        The written file of each format.

    Raises
    ------
    ConfigError
        If ``drive`` or ``params`` is invalid, or the audio needed is missing.
    """
    from avhead.export.gltf import write_glb
    from avhead.export.livelink import full_weights, write_live_link_csv, write_weights_json
    from avhead.face.animation import SKIN_TONE, check_params
    from avhead.face.render import HIDDEN_PARTS
    from avhead.retarget.arkit import BlendshapeDrive, check_drive

    check_drive(drive)
    params = check_params(params, names)
    paths = export_paths(output, formats)
    if "wav" in paths and audio is None:
        raise ConfigError("--export wav needs the speech (SPEECH): there is no audio to write")
    if audio is not None and sample_rate is None:
        raise ConfigError("sample_rate must be given with audio")
    if drive == "blendshapes":
        bd = blendshape_drive or BlendshapeDrive(rig, smoothness=smoothness, units=names)
        own = bd.weights(params, names)
        shapes, glb_weights = bd.shapes, own
        arkit = full_weights(own, bd.names)
        report = {"rig": rig.head.source, **bd.solver.report()}
    else:
        arkit_solver = None
        if "csv" in paths or "json" in paths:
            arkit_solver = reference_solver(smoothness=smoothness, units=tuple(names))
            arkit = full_weights(arkit_solver.transform(params, names=names), arkit_solver.names_)
            report = {"rig": "ict-facekit (reference)", **arkit_solver.report()}
        if "glb" in paths:
            shapes, glb_weights = unit_blendshapes(rig, params, names)
    written: dict[str, Path] = {}
    if "csv" in paths:
        written["csv"] = write_live_link_csv(
            paths["csv"], arkit, fps=fps, head_rotation=head_rotation
        )
    if "json" in paths:
        written["json"] = write_weights_json(
            paths["json"], arkit, fps=fps, head_rotation=head_rotation, report=report
        )
    if "glb" in paths:
        from avhead.face.render import face_camera
        from avhead.face.shading import mouth_shading

        written["glb"] = write_glb(
            paths["glb"],
            rig.head,
            blendshapes=shapes,
            weights=glb_weights,
            fps=fps,
            vertex_colors=mouth_shading(rig),
            skin_color=SKIN_TONE,
            hidden=HIDDEN_PARTS,
            camera=face_camera(rig.calibration, rig.candide, aspect=aspect, fill=0.72),
            aspect=aspect,
            extras={
                "generator": "avhead",
                "fps": float(fps),
                "drive": drive,
                "units": list(names),
                "audio": paths["wav"].name if "wav" in paths else None,
            },
        )
    if "wav" in paths:
        written["wav"] = _write_wav(paths["wav"], audio, int(sample_rate))
    return written


def read_head_rotation(path, n_frames: int) -> np.ndarray | None:
    """Yaw, pitch, roll ``(n_frames, 3)`` (radians) from a parameter CSV's ``ry``, ``rx``, ``rz``
    columns (as ``avhead track`` writes them, the tracked Candide-3 rotation), or ``None``."""
    import csv

    try:
        rows = list(csv.DictReader(Path(path).read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read parameter file {path}: {exc}") from exc
    if not rows or not all(c in rows[0] for c in ("rx", "ry", "rz")) or len(rows) != n_frames:
        return None
    try:
        return np.array([[float(r["ry"]), float(r["rx"]), float(r["rz"])] for r in rows])
    except (TypeError, ValueError):
        raise ConfigError(f"{path}: the rx, ry, rz columns must hold numbers") from None
