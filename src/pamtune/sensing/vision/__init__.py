"""Camera joint-angle sensing (thesis section 5.3.2): coloured-target and ArUco trackers.

Importing this package imports OpenCV.  Main entry points:

- :class:`ColorTracker` / :class:`TrackerConfig` -- three coloured targets (shoulder, elbow, hand).
- :class:`~pamtune.sensing.vision.aruco.ArucoTracker` -- ArUco markers as targets.
- :func:`~pamtune.sensing.vision.calibrate.calibrate_hsv` -- target colour from a sample frame.
- :func:`~pamtune.sensing.vision.sources.open_source` -- camera / video / folder / iterator.
- :mod:`~pamtune.sensing.vision.synthetic` -- synthetic frames at known angles.
"""
from __future__ import annotations

from .tracker import (
    DEFAULT_HSV, LABELS, STATUSES, STATUS_AMBIGUOUS, STATUS_LOST, STATUS_NO_FRAME, STATUS_OK,
    BaseTracker, Blob, ColorTargetDetector, ColorTracker, HSVRange, LinkLabeler, TrackerConfig,
    TrackResult, elbow_angles, naive_labels,
)

__all__ = [
    "DEFAULT_HSV", "LABELS", "STATUSES", "STATUS_AMBIGUOUS", "STATUS_LOST", "STATUS_NO_FRAME", "STATUS_OK",
    "BaseTracker", "Blob", "ColorTargetDetector", "ColorTracker", "HSVRange", "LinkLabeler", "TrackerConfig",
    "TrackResult", "elbow_angles", "naive_labels",
]
