"""ArUco markers as targets: the marker id says which joint it is, so no labelling heuristic.

Uses OpenCV's ``cv2.aruco.ArucoDetector(dictionary, parameters).detectMarkers(gray)`` (OpenCV
>= 4.7, present in the headless wheel).  Markers smaller than about 50 px are missed; the
APRILTAG corner refinement is far too slow for 30 Hz, so corners are refined with
``cv2.cornerSubPix`` (optionally after detecting on a downscaled image).
"""
from __future__ import annotations

import math
from typing import Sequence

import cv2
import numpy as np

from ...errors import ConfigError
from .tracker import BaseTracker, Labelling, TrackerConfig

_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 20, 0.01)


def _dictionary(name: str):
    if not hasattr(cv2, "aruco"):  # pragma: no cover - every opencv >= 4.7 wheel has it
        raise ConfigError("--targets", "aruco", "an OpenCV build with the aruco module (opencv >= 4.7)")
    key = name if name.startswith("DICT_") else "DICT_" + name
    if not hasattr(cv2.aruco, key.upper()):
        names = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
        raise ConfigError("--aruco-dict", name, "one of " + ", ".join(names))
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, key.upper()))


def quad_centre(corners: np.ndarray) -> np.ndarray:
    """Centre of a marker: intersection of the diagonals of its 4 corners (perspective-correct)."""
    c = np.asarray(corners, float).reshape(4, 2)
    p, r = c[0], c[2] - c[0]
    q, s = c[1], c[3] - c[1]
    den = r[0] * s[1] - r[1] * s[0]
    if abs(den) < 1e-9:
        return c.mean(axis=0)
    t = ((q[0] - p[0]) * s[1] - (q[1] - p[1]) * s[0]) / den
    return p + t * r


class ArucoTargetDetector:
    """Detect ArUco markers and return sub-pixel centres by id.

    Parameters
    ----------
    dictionary : str
        Predefined dictionary name, e.g. ``"DICT_4X4_50"``.
    downscale : int
        Detect on an image downscaled by this factor (1 = full resolution), then refine the
        corners at full resolution with ``cv2.cornerSubPix``.
    refine : bool
        Refine the corners with ``cv2.cornerSubPix``.
    """

    def __init__(self, dictionary: str = "DICT_4X4_50", downscale: int = 1, refine: bool = True) -> None:
        self.dictionary = _dictionary(dictionary)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        self.detector = cv2.aruco.ArucoDetector(self.dictionary, params)
        if int(downscale) < 1:
            raise ConfigError("downscale", downscale, "an integer >= 1")
        self.downscale = int(downscale)
        self.refine = bool(refine)

    def detect(self, frame: np.ndarray) -> list[tuple[int, np.ndarray, float]]:
        """Markers of a BGR or grey frame as ``(id, centre (2,), area_px)``."""
        gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        k = self.downscale
        img = gray if k == 1 else cv2.resize(gray, (gray.shape[1] // k, gray.shape[0] // k),
                                             interpolation=cv2.INTER_AREA)
        corners, ids, _ = self.detector.detectMarkers(img)
        out: list[tuple[int, np.ndarray, float]] = []
        if ids is None or len(ids) == 0:
            return out
        for c, i in zip(corners, ids.ravel()):
            c = c.reshape(4, 2).astype(np.float32)
            if k != 1:
                sx, sy = gray.shape[1] / img.shape[1], gray.shape[0] / img.shape[0]
                c = (c + 0.5) * np.array([sx, sy], np.float32) - 0.5
            if self.refine:
                side = float(np.mean(np.hypot(*(c - np.roll(c, 1, axis=0)).T)))
                w = int(max(2, min(7, side / 10)))
                c = cv2.cornerSubPix(gray, c.reshape(-1, 1, 2), (w, w), (-1, -1), _CRITERIA).reshape(4, 2)
            area = float(abs(cv2.contourArea(c)))
            out.append((int(i), quad_centre(c), area))
        return out


class ArucoTracker(BaseTracker):
    """Elbow angle from three ArUco markers (ids ``ids`` = shoulder, elbow, hand).

    Parameters
    ----------
    config : TrackerConfig, optional
        Link lengths (checked when given), Kalman smoothing; colour settings are unused.
    dictionary : str
        Predefined dictionary name.
    ids : sequence of int
        Marker ids of shoulder, elbow and hand.
    downscale : int
        Detection downscale factor (see :class:`ArucoTargetDetector`).
    """

    def __init__(self, config: TrackerConfig | None = None, dictionary: str = "DICT_4X4_50",
                 ids: Sequence[int] = (0, 1, 2), downscale: int = 1) -> None:
        super().__init__(config)
        ids = tuple(int(i) for i in ids)
        if len(ids) != 3 or len(set(ids)) != 3:
            raise ConfigError("--aruco-ids", ids, "three distinct marker ids (shoulder, elbow, hand)")
        self.ids = ids
        self.detector = ArucoTargetDetector(dictionary, downscale)

    def _measure(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray, Labelling | None]:
        found = self.detector.detect(frame)
        pts = np.array([c for _, c, _ in found], float).reshape(-1, 2)
        areas = np.array([a for _, _, a in found], float)
        mids = [i for i, _, _ in found]
        idx = []
        for want in self.ids:
            hits = [j for j, m in enumerate(mids) if m == want]
            if len(hits) > 1:
                return pts, areas, Labelling(None, math.inf, 0.0, math.nan, False,
                                             f"marker id {want} seen {len(hits)} times")
            if not hits:
                return pts, areas, Labelling(None, math.inf, 0.0, math.nan, False,
                                             f"marker id {want} not found (found ids {sorted(mids)})")
            idx.append(hits[0])
        order = (idx[0], idx[1], idx[2])
        L = self.labeler.lengths
        if L is None:
            return pts, areas, Labelling(order, 0.0, math.inf, math.nan, True)
        s, e, h = pts[idx[0]], pts[idx[1]], pts[idx[2]]
        res = abs(float(np.hypot(*(s - e))) - L[0]) + abs(float(np.hypot(*(h - e))) - L[1])
        lim = max(10.0, 0.05 * (L[0] + L[1]))
        if res > lim:
            return pts, areas, Labelling(order, res, math.inf, res, False,
                                         f"link lengths do not match (mismatch {res:.1f} px > {lim:.1f} px)")
        return pts, areas, Labelling(order, res, math.inf, res, True)

    def _judge(self, lab: Labelling, n: int, areas: np.ndarray) -> tuple[str, float, str]:
        if lab.order is None:
            st = "ambiguous" if "times" in lab.reason else "lost"
            return st, 0.0, lab.reason
        status, conf, reason = super()._judge(lab, 3, areas)
        return status, conf, reason
