"""The appearance-based Candide-3 face tracker: the paper's visual-feature extractor.

>>> from avhead.tracking import track_video, TrackerConfig
>>> result = track_video("clip.mpg", config=TrackerConfig())
>>> result.pose.shape, result.units.shape, result.unit_names
((75, 6), (75, 4), ('AUV0', 'AUV11', 'AUV2', 'AUV14'))

See docs/tracking.md for the algorithm, the units of the values and measured accuracy.
"""

from avhead.errors import TrackerConfigError, TrackingError
from avhead.tracking.config import TrackerConfig
from avhead.tracking.detect import FaceNotFoundError, Landmarks, detect_landmarks
from avhead.tracking.geometry import POSE_NAMES
from avhead.tracking.overlay import draw_overlay
from avhead.tracking.person import PersonModel
from avhead.tracking.result import TrackResult, track_video
from avhead.tracking.tracker import FaceTracker, TrackState

__all__ = [
    "track_video",
    "TrackResult",
    "TrackerConfig",
    "FaceTracker",
    "TrackState",
    "PersonModel",
    "draw_overlay",
    "detect_landmarks",
    "Landmarks",
    "POSE_NAMES",
    "TrackingError",
    "TrackerConfigError",
    "FaceNotFoundError",
]
