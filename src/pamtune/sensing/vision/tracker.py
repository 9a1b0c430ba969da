"""Coloured-target tracker: the elbow angle of the arm from one camera frame (thesis 5.3.2).

Pipeline per frame (1280x720 BGR):

1. **Find** -- downscale by ``downscale`` (default 4, bilinear), convert to HSV, ``cv2.inRange``
   and label connected components: cheap candidate regions.
2. **Refine** -- for each candidate, a small full-resolution ROI: HSV threshold, morphological
   open, keep the largest component, sub-pixel centroid from its image moments.
3. **Label** -- choose which blob is the shoulder, the elbow and the hand by scoring every
   ordered triple (:class:`LinkLabeler`): link-length consistency (known or learned lengths),
   a shoulder prior (hint or learned, the shoulder is fixed on the bench), frame-to-frame
   association (distance to the previous positions) and the bend side of the elbow.  The naive
   rule "the blob nearest the shoulder is the elbow" fails when the elbow angle is below
   about 63 deg for links of 220 and 200 px; see :func:`naive_labels`.
4. **Angle** -- interior elbow angle between elbow->shoulder and elbow->hand (0..180 deg) and
   the signed angle (CCW on screen, (-180, 180]); optional constant-velocity Kalman smoothing.
5. **Confidence and status** -- ``ok``, ``lost`` (fewer than 3 targets), ``ambiguous`` (extra
   blobs, labelling not decisive, link lengths not matching, lengths not yet learned) or
   ``no_frame``.  ``angle_deg`` is NaN unless the status is ``ok``; for ``ambiguous`` frames the
   best guess is kept in ``angle_guess_deg``.
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import cv2
import numpy as np

from ...errors import ConfigError, DataError
from .kalman import AngleKalman

LABELS = ("shoulder", "elbow", "hand")

STATUS_OK = "ok"
STATUS_LOST = "lost"
STATUS_AMBIGUOUS = "ambiguous"
STATUS_NO_FRAME = "no_frame"
STATUSES = (STATUS_OK, STATUS_LOST, STATUS_AMBIGUOUS, STATUS_NO_FRAME)


# --------------------------------------------------------------------------------------------
# colour range
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HSVRange:
    """An OpenCV HSV box (H 0..179, S and V 0..255).

    A hue range with ``lower[0] > upper[0]`` wraps through 0 (reds).

    Parameters
    ----------
    lower, upper : tuple of int
        ``(h, s, v)`` bounds, inclusive.
    """

    lower: tuple[int, int, int]
    upper: tuple[int, int, int]

    def __post_init__(self) -> None:
        lo, hi = tuple(self.lower), tuple(self.upper)
        ok = (len(lo) == 3 and len(hi) == 3 and all(0 <= v <= 179 for v in (lo[0], hi[0]))
              and all(0 <= v <= 255 for v in lo[1:] + hi[1:]) and lo[1] <= hi[1] and lo[2] <= hi[2])
        if not ok:
            raise ConfigError("hsv", f"{lo}:{hi}",
                              "lower/upper (h, s, v) with h in 0..179, s and v in 0..255, s_lo <= s_hi, v_lo <= v_hi")
        object.__setattr__(self, "lower", tuple(int(v) for v in lo))
        object.__setattr__(self, "upper", tuple(int(v) for v in hi))

    @classmethod
    def parse(cls, spec: str, field_name: str = "--hsv") -> "HSVRange":
        """Parse ``"h,s,v:h,s,v"`` (or six comma-separated integers).

        Raises
        ------
        pamtune.errors.ConfigError
            For anything else.
        """
        allowed = "'HLO,SLO,VLO:HHI,SHI,VHI' with H in 0..179 and S, V in 0..255, e.g. '40,70,40:85,255,255'"
        try:
            parts = [int(p) for p in str(spec).replace(":", ",").split(",")]
        except ValueError:
            raise ConfigError(field_name, spec, allowed) from None
        if len(parts) != 6:
            raise ConfigError(field_name, spec, allowed)
        try:
            return cls(tuple(parts[:3]), tuple(parts[3:]))  # type: ignore[arg-type]
        except ConfigError:
            raise ConfigError(field_name, spec, allowed) from None

    def mask(self, hsv: np.ndarray) -> np.ndarray:
        """Binary mask (uint8 0/255) of the pixels of an HSV image inside the range."""
        lo, hi = self.lower, self.upper
        if lo[0] <= hi[0]:
            return cv2.inRange(hsv, lo, hi)
        a = cv2.inRange(hsv, (0, lo[1], lo[2]), (hi[0], hi[1], hi[2]))
        b = cv2.inRange(hsv, (lo[0], lo[1], lo[2]), (179, hi[1], hi[2]))
        return cv2.bitwise_or(a, b)

    def __str__(self) -> str:
        return "{},{},{}:{},{},{}".format(*self.lower, *self.upper)


#: Default range: saturated greens (the thesis's green targets).
DEFAULT_HSV = HSVRange((40, 70, 40), (85, 255, 255))


# --------------------------------------------------------------------------------------------
# blobs
# --------------------------------------------------------------------------------------------
@dataclass
class Blob:
    """One detected target: sub-pixel centroid ``(x, y)`` and area in full-resolution px."""

    x: float
    y: float
    area: float


class ColorTargetDetector:
    """Find coloured targets and their sub-pixel centroids.

    Parameters
    ----------
    hsv : HSVRange
        Colour of the targets.
    downscale : int
        Factor of the coarse search (1 = search at full resolution).
    min_area_px, max_area_px : float
        Accepted blob area at full resolution.
    open_kernel : int
        Size of the square structuring element of the morphological open (0 or 1 = none).
    roi_pad_px : int
        Margin around the coarse bounding box of the full-resolution ROI.
    """

    def __init__(self, hsv: HSVRange = DEFAULT_HSV, downscale: int = 4, min_area_px: float = 40.0,
                 max_area_px: float = 40000.0, open_kernel: int = 3, roi_pad_px: int = 4) -> None:
        if int(downscale) < 1:
            raise ConfigError("downscale", downscale, "an integer >= 1")
        self.hsv = hsv
        self.downscale = int(downscale)
        self.min_area_px = float(min_area_px)
        self.max_area_px = float(max_area_px)
        self.roi_pad_px = int(roi_pad_px)
        self.kernel = (cv2.getStructuringElement(cv2.MORPH_RECT, (open_kernel, open_kernel))
                       if open_kernel and open_kernel > 1 else None)

    def detect(self, frame: np.ndarray) -> list[Blob]:
        """Detect the targets of one BGR frame.

        Parameters
        ----------
        frame : numpy.ndarray
            BGR uint8 image (H, W, 3).

        Returns
        -------
        list of Blob
            Sorted by decreasing area.
        """
        H, W = frame.shape[:2]
        k = self.downscale
        if k > 1:
            sw, sh = max(1, W // k), max(1, H // k)
            small = cv2.resize(frame, (sw, sh), interpolation=cv2.INTER_LINEAR)
            fx, fy = W / sw, H / sh
        else:
            small, fx, fy = frame, 1.0, 1.0
        coarse = self.hsv.mask(cv2.cvtColor(small, cv2.COLOR_BGR2HSV))
        n, _, stats, _ = cv2.connectedComponentsWithStats(coarse, connectivity=8)
        min_small = max(1.0, 0.25 * self.min_area_px / (fx * fy))
        pad = self.roi_pad_px
        blobs: list[Blob] = []
        for i in range(1, n):
            x, y, w, h, a = (int(v) for v in stats[i])
            if a < min_small:
                continue
            x0 = max(0, int(x * fx) - pad - int(fx))
            y0 = max(0, int(y * fy) - pad - int(fy))
            x1 = min(W, int(math.ceil((x + w) * fx)) + pad + int(fx))
            y1 = min(H, int(math.ceil((y + h) * fy)) + pad + int(fy))
            roi = frame[y0:y1, x0:x1]
            m = self.hsv.mask(cv2.cvtColor(roi, cv2.COLOR_BGR2HSV))
            if self.kernel is not None:
                m = cv2.morphologyEx(m, cv2.MORPH_OPEN, self.kernel)
            nc, lab, st, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
            if nc < 2:
                continue
            j = 1 + int(np.argmax(st[1:, cv2.CC_STAT_AREA]))
            if nc > 2:
                m = (lab == j).astype(np.uint8)
            mo = cv2.moments(m, binaryImage=True)
            area = mo["m00"]
            if area < self.min_area_px or area > self.max_area_px:
                continue
            blobs.append(Blob(x0 + mo["m10"] / area, y0 + mo["m01"] / area, float(area)))
        blobs.sort(key=lambda b: -b.area)
        return blobs


# --------------------------------------------------------------------------------------------
# geometry and labelling
# --------------------------------------------------------------------------------------------
def elbow_angles(s: Sequence[float], e: Sequence[float], h: Sequence[float]) -> tuple[float, float]:
    """Interior (0..180) and signed ((-180, 180], CCW on screen) elbow angles in degrees.

    The interior angle is between elbow->shoulder and elbow->hand; the signed angle goes from
    elbow->shoulder to elbow->hand, counter-clockwise as seen on screen (image y points down).
    """
    ux, uy = s[0] - e[0], s[1] - e[1]
    vx, vy = h[0] - e[0], h[1] - e[1]
    signed = math.degrees(math.atan2(-(ux * vy - uy * vx), ux * vx + uy * vy))
    return abs(signed), signed


def naive_labels(points: np.ndarray, shoulder_index: int) -> tuple[int, int, int]:
    """The naive heuristic: given the shoulder, the elbow is the blob nearest to it.

    Wrong whenever the hand comes closer to the shoulder than the elbow (small elbow angles).
    Provided for comparison (benchmarks); the tracker uses :class:`LinkLabeler`.
    """
    pts = np.asarray(points, float)
    rest = [i for i in range(len(pts)) if i != shoulder_index]
    d = [float(np.hypot(*(pts[i] - pts[shoulder_index]))) for i in rest]
    order = np.argsort(d)
    return shoulder_index, rest[int(order[0])], rest[int(order[1])]


@dataclass
class Labelling:
    """Outcome of :meth:`LinkLabeler.label`.

    Attributes
    ----------
    order : tuple of int or None
        Indices of (shoulder, elbow, hand) into the blob list.
    cost : float
        Score of the chosen triple (px; lower is better).
    margin : float
        Cost gap to the best triple that gives a different elbow angle (inf if none).
    residual_px : float
        Link-length mismatch of the chosen triple (NaN if lengths unknown).
    decisive : bool
        Whether the chosen triple is trustworthy (enough margin, lengths known).
    reason : str
        Why not decisive.
    """

    order: tuple[int, int, int] | None
    cost: float
    margin: float
    residual_px: float
    decisive: bool
    reason: str = ""


class LinkLabeler:
    """Assign shoulder/elbow/hand to blobs by scoring every ordered triple.

    Cost of a triple (S, E, H), in px:

    - link lengths: ``|d(S,E) - L1| + |d(E,H) - L2|`` (known, or learned from motion: over
      frames two of the three pairwise distances stay constant -- those are the links);
    - shoulder prior: ``w * min(|S - S_ref|, 60)`` with the hinted or learned shoulder position;
    - association: ``0.3 * sum(min(|P - P_pred|, 60))`` over elbow and hand, predicted from the
      previous frames (constant velocity);
    - bend side: ``0.5 * L * max(0, -bend_sign * sin(phi))`` -- swapping elbow and hand flips
      the orientation of the triangle, so a known bend side resolves the one configuration
      where lengths alone tie (d(S,H) = L1, about 63 deg for 220/200 px links).

    Parameters
    ----------
    link_lengths_px : tuple of float, optional
        (shoulder-elbow, elbow-hand) lengths; learned from motion when ``None``.
    shoulder_px : tuple of float, optional
        Known shoulder position (strong prior); otherwise learned from confident frames.
    bend_sign : int
        +1/-1 if the side the elbow bends to is known, 0 to learn it.
    margin_px : float
        Minimum cost gap to the runner-up for a decisive labelling.
    max_residual_px : float, optional
        Largest link-length mismatch accepted (default ``max(10, 0.1 * L)``).
    """

    def __init__(self, link_lengths_px: Sequence[float] | None = None,
                 shoulder_px: Sequence[float] | None = None, bend_sign: int = 0,
                 margin_px: float = 3.0, max_residual_px: float | None = None) -> None:
        if link_lengths_px is not None:
            L = tuple(float(v) for v in link_lengths_px)
            if len(L) != 2 or not all(v > 0 and math.isfinite(v) for v in L):
                raise ConfigError("link_lengths_px", link_lengths_px, "two positive lengths in px")
            self.lengths: tuple[float, float] | None = L  # type: ignore[assignment]
        else:
            self.lengths = None
        if bend_sign not in (-1, 0, 1):
            raise ConfigError("bend_sign", bend_sign, "-1, 0 or +1")
        self.lengths_given = self.lengths is not None
        self.shoulder_hint = None if shoulder_px is None else np.asarray(shoulder_px, float)
        self.bend_given = int(bend_sign)
        self.margin_px = float(margin_px)
        self.max_residual_px = max_residual_px
        self.reset()

    # -- state ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything learned from frames (keeps the given lengths/hints)."""
        if not self.lengths_given:
            self.lengths = None
        self.shoulder_ref: np.ndarray | None = None
        self.bend_sign = self.bend_given
        self._bend_votes: list[int] = []
        self._prev: np.ndarray | None = None
        self._vel: np.ndarray | None = None
        self._age = 10 ** 9
        self._learn_pts: list[np.ndarray] = []

    @property
    def ready(self) -> bool:
        """True once link lengths are known (given or learned)."""
        return self.lengths is not None

    # -- scoring ----------------------------------------------------------------------------
    def _costs(self, pts: np.ndarray, perms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        S, E, Hd = pts[perms[:, 0]], pts[perms[:, 1]], pts[perms[:, 2]]
        dse = np.hypot(*(S - E).T)
        deh = np.hypot(*(Hd - E).T)
        cost = np.zeros(len(perms))
        if self.lengths is not None:
            res = np.abs(dse - self.lengths[0]) + np.abs(deh - self.lengths[1])
            cost += res
            Lm = 0.5 * (self.lengths[0] + self.lengths[1])
        else:
            res = np.full(len(perms), np.nan)
            Lm = 0.5 * (dse + deh)
        sref = self.shoulder_hint if self.shoulder_hint is not None else self.shoulder_ref
        if sref is not None:
            w = 1.0 if self.shoulder_hint is not None else 0.3
            cost += w * np.minimum(np.hypot(*(S - sref).T), 60.0)
        if self._prev is not None and self._age <= 5:
            pred = self._prev + (self._vel * self._age if self._vel is not None else 0.0)
            cost += 0.3 * (np.minimum(np.hypot(*(E - pred[1]).T), 60.0)
                           + np.minimum(np.hypot(*(Hd - pred[2]).T), 60.0))
        u, v = S - E, Hd - E
        cross = -(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
        sin_phi = cross / np.maximum(dse * deh, 1e-9)
        if self.bend_sign:
            cost += 0.5 * Lm * np.maximum(0.0, -self.bend_sign * sin_phi)
        dot = (u * v).sum(axis=1)
        ang = np.degrees(np.arctan2(np.abs(cross), dot))
        return cost, res, ang

    def label(self, points: np.ndarray) -> Labelling:
        """Choose (shoulder, elbow, hand) among ``points`` (n >= 3, shape (n, 2))."""
        pts = np.asarray(points, float)
        n = len(pts)
        if n < 3:
            return Labelling(None, math.inf, 0.0, math.nan, False, f"{n} target(s), 3 needed")
        perms = np.array(list(itertools.permutations(range(n), 3)))
        cost, res, ang = self._costs(pts, perms)
        best = int(np.argmin(cost))
        other = np.abs(ang - ang[best]) > 0.5
        margin = float(np.min(cost[other]) - cost[best]) if other.any() else math.inf
        order = tuple(int(i) for i in perms[best])
        r = float(res[best])
        if self.lengths is None:
            return Labelling(order, float(cost[best]), margin, r, False,
                             "link lengths not known yet (give them, or move the arm so they are learned)")
        lim = self.max_residual_px if self.max_residual_px is not None else max(10.0, 0.05 * sum(self.lengths))
        if r > lim:
            return Labelling(order, float(cost[best]), margin, r, False,
                             f"link lengths do not match (mismatch {r:.1f} px > {lim:.1f} px)")
        if margin < self.margin_px:
            return Labelling(order, float(cost[best]), margin, r, False,
                             f"labelling not decisive (margin {margin:.1f} px)")
        return Labelling(order, float(cost[best]), margin, r, True)

    # -- learning -----------------------------------------------------------------------------
    def observe(self, points: np.ndarray, labelling: Labelling | None, accepted: bool) -> None:
        """Update association state and learned quantities after a frame.

        Parameters
        ----------
        points : numpy.ndarray
            All blob centroids of the frame.
        labelling : Labelling or None
            The labelling used for the frame.
        accepted : bool
            Whether the frame was reported ``ok``.
        """
        pts = np.asarray(points, float)
        self._age += 1
        if accepted and labelling is not None and labelling.order is not None:
            cur = pts[list(labelling.order)]
            if self._prev is not None and self._age <= 2:
                self._vel = (cur - self._prev) / self._age
            else:
                self._vel = None
            self._prev = cur
            self._age = 0
            if self.shoulder_hint is None:
                self.shoulder_ref = cur[0].copy() if self.shoulder_ref is None else 0.8 * self.shoulder_ref + 0.2 * cur[0]
            if not self.bend_given and self.bend_sign == 0:
                _, signed = elbow_angles(*cur)
                if 15.0 < abs(signed) < 165.0:
                    self._bend_votes.append(1 if signed > 0 else -1)
                    if len(self._bend_votes) >= 5:
                        if abs(sum(self._bend_votes[-5:])) == 5:
                            self.bend_sign = self._bend_votes[-1]
                        self._bend_votes = self._bend_votes[-5:]
        if self.lengths is None and len(pts) == 3:
            self._learn(pts)

    def _learn(self, pts: np.ndarray) -> None:
        """Learn link lengths from motion: track the 3 blobs by nearest-neighbour association."""
        if self._learn_pts:
            last = self._learn_pts[-1]
            perms = list(itertools.permutations(range(3)))
            d = [float(np.hypot(*(pts[list(p)] - last).T).sum()) for p in perms]
            p = perms[int(np.argmin(d))]
            if max(np.hypot(*(pts[list(p)] - last).T)) > 80.0:  # lost track: start again
                self._learn_pts = []
                p = (0, 1, 2)
            pts = pts[list(p)]
        self._learn_pts.append(pts)
        self._learn_pts = self._learn_pts[-200:]
        if len(self._learn_pts) < 12:
            return
        arr = np.stack(self._learn_pts)  # (T, 3, 2)
        pairs = [(0, 1), (0, 2), (1, 2)]
        dist = np.stack([np.hypot(*(arr[:, i] - arr[:, j]).T) for i, j in pairs], axis=1)
        sd = dist.std(axis=0)
        o = np.argsort(sd)
        if sd[o[2]] < 5.0 or sd[o[1]] > max(1.0, 0.1 * sd[o[2]]):
            return
        a, b = pairs[o[0]], pairs[o[1]]
        elbow = (set(a) & set(b)).pop()
        ends = [i for i in range(3) if i != elbow]
        spread = [float(arr[:, i].std(axis=0).sum()) for i in ends]
        s_i, h_i = (ends[0], ends[1]) if spread[0] <= spread[1] else (ends[1], ends[0])
        l1 = float(np.hypot(*(arr[:, s_i] - arr[:, elbow]).T).mean())
        l2 = float(np.hypot(*(arr[:, h_i] - arr[:, elbow]).T).mean())
        self.lengths = (l1, l2)


# --------------------------------------------------------------------------------------------
# result and tracker
# --------------------------------------------------------------------------------------------
@dataclass
class TrackResult:
    """Tracker output for one frame.

    Attributes
    ----------
    seq : int
        Sequence number (0, 1, ... per tracker).
    timestamp : float
        Capture time, wall clock (``time.time()``), s.
    t_mono : float
        Capture time, ``time.monotonic()``, s.
    angle_deg : float
        Reported interior elbow angle (Kalman-filtered when smoothing is on), 0..180 deg;
        NaN unless ``status == "ok"``.
    angle_raw_deg : float
        Unfiltered angle (NaN unless ok).
    signed_angle_deg : float
        Signed angle, (-180, 180] deg, CCW on screen (NaN unless ok).
    angle_guess_deg : float
        Best-guess angle also for ``ambiguous`` frames (NaN when lost / no frame).
    confidence : float
        0..1.
    status : str
        ``"ok"``, ``"lost"``, ``"ambiguous"`` or ``"no_frame"``.
    centroids : numpy.ndarray
        (n, 2) sub-pixel centroids of every detected blob/marker.
    labels : tuple of str
        Label of each centroid: ``"shoulder"``, ``"elbow"``, ``"hand"`` or ``"extra"``
        (``"?"`` when no labelling was made).
    areas : numpy.ndarray
        Blob areas (px).
    reason : str
        Human-readable reason for a status other than ok.
    proc_ms : float
        Processing time of the frame (ms).
    """

    seq: int
    timestamp: float
    t_mono: float
    angle_deg: float
    angle_raw_deg: float
    signed_angle_deg: float
    angle_guess_deg: float
    confidence: float
    status: str
    centroids: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    labels: tuple[str, ...] = ()
    areas: np.ndarray = field(default_factory=lambda: np.zeros(0))
    reason: str = ""
    proc_ms: float = 0.0

    @property
    def ok(self) -> bool:
        """True when the angle is valid."""
        return self.status == STATUS_OK

    @property
    def points(self) -> dict[str, tuple[float, float]]:
        """Labelled joint positions ``{"shoulder": (x, y), ...}`` (only labelled ones)."""
        return {lab: (float(c[0]), float(c[1])) for lab, c in zip(self.labels, self.centroids) if lab in LABELS}

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python dictionary (JSON-friendly; NaN stays NaN)."""
        return {
            "seq": self.seq, "timestamp": self.timestamp, "t_mono": self.t_mono,
            "angle_deg": self.angle_deg, "angle_raw_deg": self.angle_raw_deg,
            "signed_angle_deg": self.signed_angle_deg, "angle_guess_deg": self.angle_guess_deg,
            "confidence": self.confidence, "status": self.status,
            "centroids": [[float(x), float(y)] for x, y in self.centroids], "labels": list(self.labels),
            "reason": self.reason, "proc_ms": self.proc_ms,
        }


@dataclass
class TrackerConfig:
    """Settings of :class:`ColorTracker` (and the labelling / smoothing of every tracker).

    Parameters
    ----------
    hsv : HSVRange
        Target colour.
    downscale : int
        Coarse-search factor.
    min_area_px, max_area_px : float
        Accepted target area (px at full resolution).
    open_kernel : int
        Morphological-open kernel size.
    link_lengths_px : tuple of float, optional
        Known (upper, fore) link lengths in px; learned from motion if ``None``.
    shoulder_px : tuple of float, optional
        Known shoulder position in px.
    bend_sign : int
        Known bend side (+1/-1) or 0 to learn it.
    margin_px : float
        Decisiveness margin of the labelling (px).
    max_blobs : int
        More candidate blobs than this: ambiguous without labelling.
    accept_extra_blobs : bool
        Report ``ok`` with more than 3 blobs when the labelling is clearly decisive
        (margin >= 3 * ``margin_px``); otherwise extra blobs always give ``ambiguous``.
    min_confidence : float
        Below this confidence (e.g. a badly occluded target: blob areas very unequal) the frame
        is reported ``ambiguous``.
    kalman : bool
        Smooth the reported angle with :class:`~pamtune.sensing.vision.kalman.AngleKalman`.
    kalman_accel_std_deg_s2, kalman_meas_std_deg : float
        Filter tuning.
    """

    hsv: HSVRange = DEFAULT_HSV
    downscale: int = 4
    min_area_px: float = 40.0
    max_area_px: float = 40000.0
    open_kernel: int = 3
    link_lengths_px: tuple[float, float] | None = None
    shoulder_px: tuple[float, float] | None = None
    bend_sign: int = 0
    margin_px: float = 3.0
    max_blobs: int = 8
    accept_extra_blobs: bool = False
    min_confidence: float = 0.05
    kalman: bool = False
    kalman_accel_std_deg_s2: float = 3000.0
    kalman_meas_std_deg: float = 0.3


class BaseTracker:
    """Common part of the trackers: labelling, angle, confidence, status, smoothing, seq."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        c = self.config
        self.labeler = LinkLabeler(c.link_lengths_px, c.shoulder_px, c.bend_sign, c.margin_px)
        self.kalman = AngleKalman(c.kalman_accel_std_deg_s2, c.kalman_meas_std_deg) if c.kalman else None
        self._seq = 0

    def reset(self) -> None:
        """Forget the frame history (association, learned quantities, filter); seq continues."""
        self.labeler.reset()
        if self.kalman is not None:
            self.kalman.reset()

    # subclasses return (centroids (n,2), areas (n,), fixed labelling or None, reason)
    def _measure(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray, Labelling | None]:
        raise NotImplementedError

    def process(self, frame: np.ndarray | None, timestamp: float | None = None,
                t_mono: float | None = None, t_source: float | None = None) -> TrackResult:
        """Track one frame.

        Parameters
        ----------
        frame : numpy.ndarray or None
            BGR uint8 frame (a grey frame is accepted); ``None`` = the source delivered no frame.
        timestamp : float, optional
            Wall-clock capture time (default ``time.time()``).
        t_mono : float, optional
            Monotonic capture time (default ``time.monotonic()``).
        t_source : float, optional
            Time on the source's own clock (video position) used by the Kalman filter
            (default ``t_mono``).

        Returns
        -------
        TrackResult
            Never raises for a frame without targets: the status says what happened.
        """
        t0 = time.perf_counter()
        seq = self._seq
        self._seq += 1
        ts = time.time() if timestamp is None else float(timestamp)
        tm = time.monotonic() if t_mono is None else float(t_mono)
        tsrc = tm if t_source is None else float(t_source)
        nan = math.nan
        if frame is None or getattr(frame, "size", 0) == 0:
            self.labeler.observe(np.zeros((0, 2)), None, False)
            return TrackResult(seq, ts, tm, nan, nan, nan, nan, 0.0, STATUS_NO_FRAME,
                               reason="no frame from the source", proc_ms=1e3 * (time.perf_counter() - t0))
        frame = _as_bgr(frame)
        pts, areas, fixed = self._measure(frame)
        n = len(pts)
        if fixed is not None:
            lab = fixed
        elif n < 3:
            lab = Labelling(None, math.inf, 0.0, math.nan, False, f"{n} target(s) found, 3 needed")
        else:
            use = np.arange(n)
            if n > self.config.max_blobs:
                use = np.argsort(-areas)[: self.config.max_blobs]
            sub = self.labeler.label(pts[use])
            if sub.order is not None:
                sub.order = tuple(int(use[i]) for i in sub.order)  # type: ignore[assignment]
            lab = sub
        status, conf, reason = self._judge(lab, n, areas)
        labels = ["?"] * n
        guess = raw = signed = filt = nan
        if lab.order is not None:
            labels = ["extra"] * n
            for name, i in zip(LABELS, lab.order):
                labels[i] = name
            s, e, h = (pts[i] for i in lab.order)
            guess, sg = elbow_angles(s, e, h)
            if status == STATUS_OK:
                raw, signed = guess, sg
                filt = self.kalman.update(tsrc, raw, conf) if self.kalman is not None else raw
        self.labeler.observe(pts, lab, status == STATUS_OK)
        return TrackResult(seq, ts, tm, filt, raw, signed, guess, conf, status, pts, tuple(labels), areas,
                           reason, 1e3 * (time.perf_counter() - t0))

    def _judge(self, lab: Labelling, n: int, areas: np.ndarray) -> tuple[str, float, str]:
        if lab.order is None:
            st = STATUS_AMBIGUOUS if n > 3 else STATUS_LOST
            return st, 0.0, lab.reason
        c = self.config
        L = self.labeler.lengths
        if L is not None and math.isfinite(lab.residual_px):
            scale = max(4.0, 0.015 * (L[0] + L[1]))
            f_res = math.exp(-((lab.residual_px / scale) ** 2))
        else:
            f_res = 0.5
        f_margin = 1.0 - math.exp(-lab.margin / 8.0) if math.isfinite(lab.margin) else 1.0
        a = areas[list(lab.order)] if len(areas) else np.ones(3)
        f_area = float(np.clip((a.min() / max(a.max(), 1e-9) - 0.5) / 0.45, 0.0, 1.0)) if len(a) else 1.0
        f_count = 1.0 if n == 3 else 0.5
        conf = float(np.clip(f_res * f_margin * f_area * f_count, 0.0, 1.0))
        if not lab.decisive:
            return STATUS_AMBIGUOUS, min(conf, 0.3), lab.reason
        if n > 3 and not (c.accept_extra_blobs and lab.margin >= 3 * c.margin_px):
            return STATUS_AMBIGUOUS, min(conf, 0.3), f"{n} targets found, 3 expected (extra blobs)"
        if conf < c.min_confidence:
            return STATUS_AMBIGUOUS, conf, f"confidence {conf:.3f} below {c.min_confidence} (occluded or deformed target?)"
        return STATUS_OK, conf, ""


class ColorTracker(BaseTracker):
    """Tracker of three coloured targets (shoulder, elbow, hand).

    Parameters
    ----------
    config : TrackerConfig, optional
        Settings (defaults: green targets, learned link lengths).

    Examples
    --------
    >>> from pamtune.sensing.vision import ColorTracker, TrackerConfig
    >>> from pamtune.sensing.vision.synthetic import ArmScene, render_arm
    >>> trk = ColorTracker(TrackerConfig(link_lengths_px=(220, 200)))
    >>> r = trk.process(render_arm(ArmScene(), 90.0).image)
    >>> r.status, round(r.angle_deg)
    ('ok', 90)
    """

    def __init__(self, config: TrackerConfig | None = None) -> None:
        super().__init__(config)
        c = self.config
        self.detector = ColorTargetDetector(c.hsv, c.downscale, c.min_area_px, c.max_area_px, c.open_kernel)

    def _measure(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray, Labelling | None]:
        blobs = self.detector.detect(frame)
        pts = np.array([[b.x, b.y] for b in blobs], float).reshape(-1, 2)
        areas = np.array([b.area for b in blobs], float)
        return pts, areas, None


def _as_bgr(frame: np.ndarray) -> np.ndarray:
    f = np.asarray(frame)
    if f.dtype != np.uint8:
        raise DataError(f"frame must be uint8, got {f.dtype}")
    if f.ndim == 2:
        return cv2.cvtColor(f, cv2.COLOR_GRAY2BGR)
    if f.ndim == 3 and f.shape[2] == 4:
        return cv2.cvtColor(f, cv2.COLOR_BGRA2BGR)
    if f.ndim == 3 and f.shape[2] == 3:
        return f
    raise DataError(f"frame must be (H, W), (H, W, 3) or (H, W, 4), got shape {f.shape}")
