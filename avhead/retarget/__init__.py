"""Mapping Candide-3 onto a complex head (section 5 of the paper): projection, interpolation,
rules for uncovered and disconnected parts, and the rig file with the precomputed operator.

>>> from avhead.face.head import load_head
>>> from avhead.face.calibration import auto_calibrate
>>> from avhead.retarget import build_rig
>>> head = load_head("lee-perry-smith")
>>> rig = build_rig(head, auto_calibrate(head))
>>> vertices = rig.deform_units([0.0, 0.8, 0.0, 0.0])   # AUV0, AUV11 (jaw drop), AUV2, AUV14
"""

from avhead.retarget.projection import Projection, project_candide
from avhead.retarget.rig import RIG_FORMAT, RIG_VERSION, Rig, build_rig, load_rig, prepare_head

__all__ = [
    "Rig",
    "build_rig",
    "load_rig",
    "prepare_head",
    "Projection",
    "project_candide",
    "RIG_FORMAT",
    "RIG_VERSION",
]
