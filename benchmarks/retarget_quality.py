#!/usr/bin/env python3
"""Quality of the retargeting rules on the reference heads, printed and saved as JSON.

    AVHEAD_DATA=../shared/data nice -n 10 python benchmarks/retarget_quality.py

For Lee Perry-Smith and ICT-FaceKit (automatic calibrations) and the three interpolation rules
(``paper``: eqs. 4-5; ``barycentric``: UV barycentric displacements; ``barycentric+rigid``: the
same with the skull's rigid motion compensated, the default):

* **rigid motion**: Candide-3 rotated by 5 degrees about each axis (through its centroid) or
  translated by 0.1 face heights; the largest and RMS distance between the retargeted head and
  the rigidly moved head, in face heights, over the interpolated face and over all skin;
* **continuity**: under AUV0 = 0.5, AUV11 = 1, AUV2 = 0.5, AUV14 = 0.5, the largest ratio over
  mesh edges of |d_a - d_b| / |x_a - x_b| (the local stretch), relative to the same ratio over
  Candide-3's own edges;
* **jawOpen** (ICT-FaceKit): best scalar fit of the retargeted AUV11 to the artist's
  ``jawOpen`` blendshape over the face's 9,409 vertices, error normalised by the blendshape's
  norm (see :func:`avhead.retarget.compare.jaw_open_fit`);
* the projection report (distances, jumps found and repaired);
* **blendshape drive** (``--drive blendshapes``): ICT-FaceKit written as a .glb whose morph
  targets are its ARKit expression deltas (``mesh.extras.targetNames``), loaded back as any
  head file, calibrated automatically; AUV11 drives it through the retargeting rule and through
  its own blendshapes (:class:`avhead.retarget.arkit.BlendshapeDrive`: bounded least-squares
  weights); both displacements are fitted to the glb's own ``jawOpen`` target over the face
  part (M_Face, 9,409 welded vertices), at AUV11 = 1 (as above) and 0.5 (speech's range). The
  same for the reference OBJ with its deltas file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "results" / "retarget_quality.json"
RULES = {
    "paper": {"interpolation": "paper"},
    "barycentric": {"interpolation": "barycentric", "rigid_compensation": False},
    "barycentric+rigid": {"interpolation": "barycentric", "rigid_compensation": True},
}


def continuity(rig) -> float:
    values = np.array([0.5, 1.0, 0.5, 0.5])
    d = rig.displacement(values)
    cd = rig.unit_basis() @ values
    c = rig.candide_rest
    e = np.unique(np.sort(rig.candide.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), 1), axis=0)
    ref = np.max(
        np.linalg.norm(cd[e[:, 0]] - cd[e[:, 1]], axis=1)
        / np.linalg.norm(c[e[:, 0]] - c[e[:, 1]], axis=1).clip(1e-12)
    )
    weld = rig.head.weld
    first = np.zeros(rig.head.n_welded, dtype=int)
    first[weld[::-1]] = np.arange(len(weld))[::-1]
    skin_w = np.zeros(rig.head.n_welded, dtype=bool)
    skin_w[weld[rig.head.role_mask("skin")]] = True
    wf = rig.head.welded_faces
    edges = np.unique(np.sort(wf[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), 1), axis=0)
    edges = edges[skin_w[edges].all(1)]
    dw, xw = d[first], rig.rest[first]
    ratio = np.linalg.norm(dw[edges[:, 0]] - dw[edges[:, 1]], axis=1) / np.linalg.norm(
        xw[edges[:, 0]] - xw[edges[:, 1]], axis=1
    ).clip(1e-12)
    return float(ratio.max() / ref)


def blendshape_rows(candide) -> dict:
    """Jaw drop against ICT-FaceKit's jawOpen, driven by the rule and by the head's blendshapes."""
    import os
    import tempfile
    import time

    from avhead.export.gltf import write_glb
    from avhead.face.calibration import auto_calibrate
    from avhead.face.head import load_head
    from avhead.retarget import build_rig
    from avhead.retarget.arkit import BlendshapeDrive, head_blendshapes, ict_blendshapes
    from avhead.retarget.compare import displacement_fit

    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        ict = load_head("ict-facekit")
        glb = Path(tmp) / "ict-facekit-arkit.glb"
        t0 = time.perf_counter()
        write_glb(glb, ict, blendshapes=ict_blendshapes(ict))
        glb_seconds = time.perf_counter() - t0
        for label, source in (("ict-facekit glb (morph targets)", glb), ("ict-facekit", None)):
            head = load_head(source if source is not None else "ict-facekit")
            cal = auto_calibrate(head, candide=candide)
            rig = build_rig(head, cal, candide=candide)
            t0 = time.perf_counter()
            shapes = head_blendshapes(rig)
            drive = BlendshapeDrive(rig, blendshapes=shapes)
            fit_seconds = time.perf_counter() - t0
            jaw = shapes.deltas[shapes.names.index("jawOpen")]
            first = np.zeros(rig.head.n_welded, dtype=int)
            first[rig.head.weld[::-1]] = np.arange(rig.head.n_vertices)[::-1]
            mask = np.zeros(rig.head.n_vertices, dtype=bool)
            face = int(rig.head.part_names.index("M_Face"))
            in_face = np.zeros(rig.head.n_vertices, dtype=bool)
            in_face[rig.head.offsets[face] : rig.head.offsets[face + 1]] = True
            mask[first[np.unique(rig.head.weld[in_face])]] = True
            rows = {}
            for value in (1.0, 0.5):
                u = np.array([0.0, value, 0.0, 0.0])
                w = drive.weights(u[None])[0]
                rows[f"AUV11={value:g}"] = {
                    "retarget (barycentric + rigid)": displacement_fit(
                        rig.displacement(u), jaw, mask
                    ),
                    "blendshapes": {
                        **displacement_fit(drive.shapes.displacement(w), jaw, mask),
                        "weights": {
                            n: round(float(x), 4) for n, x in zip(drive.names, w, strict=True) if x
                        },
                    },
                }
            result[label] = {
                "file": "written from heads/ict-facekit (temporary)"
                if source
                else "heads/ict-facekit",
                "glb_megabytes": round(os.path.getsize(glb) / 1e6, 2) if source else None,
                "glb_write_seconds": round(glb_seconds, 2) if source else None,
                "n_shapes": len(shapes.names),
                "solver": drive.solver.report(),
                "solver_fit_seconds": round(fit_seconds, 3),
                "jaw_open": rows,
            }
    print("\njaw drop (AUV11) against the artist's jawOpen, face part, best scalar fit:")
    print(f"{'head':34} {'AUV11':>5} {'retarget err':>12} {'blendshapes err':>15} {'corr r/b':>11}")
    for label, entry in result.items():
        for key, row in entry["jaw_open"].items():
            r, b = row["retarget (barycentric + rigid)"], row["blendshapes"]
            print(
                f"{label:34} {key.split('=')[1]:>5} {r['relative_error']:12.3f} "
                f"{b['relative_error']:15.3f} {r['correlation']:5.3f}/{b['correlation']:5.3f}"
            )
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, default=OUT)
    args = parser.parse_args(argv)
    from avhead.candide import load_candide
    from avhead.data import data_path
    from avhead.face.calibration import auto_calibrate
    from avhead.face.head import load_head
    from avhead.retarget import build_rig
    from avhead.retarget.compare import jaw_open_fit, rigid_motion_error
    from avhead.retarget.operator import REGION_FACE

    candide = load_candide()
    deltas = data_path("heads/ict-facekit/ict_blendshape_deltas.npz")
    out = {"benchmark": "retarget_quality", "heads": {}}
    for name in ("lee-perry-smith", "ict-facekit"):
        head = load_head(name)
        cal = auto_calibrate(head, candide=candide)
        face_h = cal.pose.scale * float(np.ptp(candide.vertices[:, 1]))
        entry = {"calibration_rms": cal.fit.get("rms_point_to_plane"), "rules": {}}
        for rule, options in RULES.items():
            rig = build_rig(head, cal.with_options(**options), candide=candide)
            region = rig.region[rig.head.weld]
            res = {}
            for label, kwargs in (
                ("rotate 5 deg x", {"rotation": (np.radians(5), 0, 0)}),
                ("rotate 5 deg y", {"rotation": (0, np.radians(5), 0)}),
                ("rotate 5 deg z", {"rotation": (0, 0, np.radians(5))}),
                ("translate 0.1 face heights", {"translation": (0.1 * face_h, 0.05 * face_h, 0)}),
            ):
                skin = rigid_motion_error(rig, **kwargs)
                # the same over the interpolated face region only
                head_mask = rig.head.role_mask("skin") & (region == REGION_FACE)
                center = rig.candide_rest.mean(0)
                from avhead.candide import rotation_matrix

                rot = rotation_matrix(*kwargs.get("rotation", (0, 0, 0)))
                t = np.asarray(kwargs.get("translation", (0, 0, 0)), dtype=float)
                got = rig.deform((rig.candide_rest - center) @ rot.T + center + t)
                want = (rig.rest - center) @ rot.T + center + t
                err = np.linalg.norm(got - want, axis=1)[head_mask] / face_h
                res[label] = {
                    "skin_max": skin["max"],
                    "skin_rms": skin["rms"],
                    "face_max": float(err.max()),
                    "face_rms": float(np.sqrt(np.mean(err**2))),
                }
            entry["rules"][rule] = {
                "rigid_motion": res,
                "continuity_ratio": continuity(rig),
                "operator_nnz": int(rig.operator.nnz),
            }
            if "paper_rule" in rig.report:
                entry["rules"][rule]["paper_rule"] = rig.report["paper_rule"]
            if name == "ict-facekit":
                entry["rules"][rule]["jaw_open"] = jaw_open_fit(rig, deltas)
        p = rig.report["projection"]
        entry["projection"] = {
            k: p[k]
            for k in (
                "n_control",
                "mean_distance",
                "max_distance",
                "changed_by_repair",
                "max_geodesic_ratio",
            )
        }
        entry["projection"]["initial_jumps"] = len(p["initial_jumps"])
        entry["projection"]["remaining_jumps"] = len(p["remaining_jumps"])
        entry["projection"]["distances_in_face_heights"] = {
            "mean": p["mean_distance"] / face_h,
            "max": p["max_distance"] / face_h,
        }
        entry["mouth"] = rig.report["mouth"]
        entry["mouth"].pop("lip_line", None)
        entry["regions"] = {k: rig.report[k] for k in ("inside", "outside_faded", "outside_still")}
        out["heads"][name] = entry
        print(f"\n{name}: projection {entry['projection']}")
        print(
            f"{'rule':18} {'rot max (face)':>14} {'rot max (skin)':>14} {'trans max (face)':>16} "
            f"{'trans max (skin)':>16} {'continuity':>10} {'jawOpen err':>11}"
        )
        for rule, r in entry["rules"].items():
            rot_face = max(
                r["rigid_motion"][k]["face_max"] for k in r["rigid_motion"] if "rotate" in k
            )
            rot_skin = max(
                r["rigid_motion"][k]["skin_max"] for k in r["rigid_motion"] if "rotate" in k
            )
            tr = r["rigid_motion"]["translate 0.1 face heights"]
            jaw = r.get("jaw_open", {}).get("relative_error")
            print(
                f"{rule:18} {rot_face:14.2e} {rot_skin:14.2e} {tr['face_max']:16.2e} "
                f"{tr['skin_max']:16.2e} {r['continuity_ratio']:10.2f} "
                f"{'' if jaw is None else f'{jaw:.3f}':>11}"
            )
    out["blendshape_drive"] = blendshape_rows(candide)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
