"""Colour calibration: estimate the HSV range of the targets from a sample frame.

Without a hint, the saturated pixels of the frame are histogrammed by hue (circular, 180
OpenCV hue bins); each dominant hue cluster gives a candidate range, and the candidate whose
mask contains ``n_targets`` compact, similar-sized blobs wins (a large red poster is a saturated
hue cluster too, but not three discs).  With a click (a pixel on one target) or an ROI (a box
around the targets), only those pixels are used.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from ...errors import ConfigError, DataError
from .tracker import HSVRange


@dataclass
class Calibration:
    """Result of :func:`calibrate`.

    Attributes
    ----------
    hsv : HSVRange
        Estimated range.
    hue_peak : int
        Dominant hue (OpenCV units, 0..179).
    n_blobs : int
        Target-like blobs the range finds in the sample frame.
    score : float
        Score of the winning candidate (higher is better).
    """

    hsv: HSVRange
    hue_peak: int
    n_blobs: int
    score: float


def _circ_offset(h: np.ndarray, peak: int) -> np.ndarray:
    d = (h.astype(np.int32) - peak + 90) % 180 - 90
    return d


def _range_from_pixels(hsv_px: np.ndarray, peak: int, hue_halfwidth: int = 12) -> HSVRange | None:
    d = _circ_offset(hsv_px[:, 0], peak)
    sel = hsv_px[np.abs(d) <= hue_halfwidth]
    if len(sel) < 10:
        return None
    dd = _circ_offset(sel[:, 0], peak)
    lo_off, hi_off = np.percentile(dd, [1, 99])
    lo_h = int((peak + int(np.floor(lo_off)) - 5) % 180)
    hi_h = int((peak + int(np.ceil(hi_off)) + 5) % 180)
    s_lo = int(np.clip(np.percentile(sel[:, 1], 2) * 0.6, 30, 250))
    v_lo = int(np.clip(np.percentile(sel[:, 2], 2) * 0.5, 20, 250))
    return HSVRange((lo_h, s_lo, v_lo), (hi_h, 255, 255))


def _hue_peaks(h: np.ndarray, k: int = 4) -> list[int]:
    hist = np.bincount(h.astype(np.int64), minlength=180).astype(float)[:180]
    kern = np.array([1, 2, 3, 2, 1], float)
    sm = np.convolve(np.r_[hist[-2:], hist, hist[:2]], kern, mode="valid")
    peaks: list[int] = []
    work = sm.copy()
    for _ in range(k):
        p = int(np.argmax(work))
        if work[p] <= 0 or (peaks and work[p] < 0.02 * sm[peaks[0]]):
            break
        peaks.append(p)
        for dlt in range(-10, 11):
            work[(p + dlt) % 180] = 0.0
    return peaks


def _blob_score(frame_small: np.ndarray, rng: HSVRange, n_targets: int) -> tuple[float, int]:
    m = rng.mask(cv2.cvtColor(frame_small, cv2.COLOR_BGR2HSV))
    m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((2, 2), np.uint8))
    n, _, st, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n <= 1:
        return 0.0, 0
    areas = st[1:, cv2.CC_STAT_AREA].astype(float)
    fill = areas / np.maximum(1.0, st[1:, cv2.CC_STAT_WIDTH] * st[1:, cv2.CC_STAT_HEIGHT].astype(float))
    aspect = (np.minimum(st[1:, cv2.CC_STAT_WIDTH], st[1:, cv2.CC_STAT_HEIGHT])
              / np.maximum(1, np.maximum(st[1:, cv2.CC_STAT_WIDTH], st[1:, cv2.CC_STAT_HEIGHT])))
    compact = (fill > 0.55) & (aspect > 0.6) & (areas >= 4)
    big = np.sort(areas[compact])[::-1][:n_targets]
    n_blobs = int(compact.sum())
    if len(big) == 0:
        return 0.0, 0
    similar = float(big.min() / big.max())
    score = min(len(big), n_targets) / n_targets * (0.5 + 0.5 * similar)
    score -= 0.1 * max(0, n_blobs - n_targets)
    return score, n_blobs


def calibrate(frame: np.ndarray, roi: Sequence[int] | None = None, click: Sequence[int] | None = None,
              n_targets: int = 3, s_min: int = 80, v_min: int = 40) -> Calibration:
    """Estimate the HSV range of the targets in a sample frame.

    Parameters
    ----------
    frame : numpy.ndarray
        BGR uint8 frame showing the targets.
    roi : (x, y, w, h), optional
        Only use pixels inside this box (e.g. drawn around the targets).
    click : (x, y), optional
        A pixel on one target: the pixels within 6 px of it give the hue.
    n_targets : int
        Number of targets expected (3 for the arm).
    s_min, v_min : int
        Minimum saturation / value of a pixel to count as coloured.

    Returns
    -------
    Calibration
        Range and diagnostics.

    Raises
    ------
    pamtune.errors.DataError
        If the frame contains no saturated colour at all.
    pamtune.errors.ConfigError
        For a malformed ``roi`` / ``click``.
    """
    img = np.asarray(frame)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise DataError(f"calibration frame must be BGR uint8 (H, W, 3), got {img.shape} {img.dtype}")
    H, W = img.shape[:2]
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    if click is not None:
        if len(click) != 2:
            raise ConfigError("click", click, "(x, y) pixel inside the frame")
        x, y = int(round(click[0])), int(round(click[1]))
        if not (0 <= x < W and 0 <= y < H):
            raise ConfigError("click", click, f"(x, y) inside the {W}x{H} frame")
        roi = (max(0, x - 6), max(0, y - 6), 13, 13)
    if roi is not None:
        if len(roi) != 4 or roi[2] <= 0 or roi[3] <= 0:
            raise ConfigError("roi", roi, "(x, y, w, h) with w, h > 0")
        x, y, w, h = (int(v) for v in roi)
        sample = hsv[max(0, y):min(H, y + h), max(0, x):min(W, x + w)].reshape(-1, 3)
    else:
        sample = hsv.reshape(-1, 3)
    sat = sample[(sample[:, 1] >= s_min) & (sample[:, 2] >= v_min)]
    if len(sat) < 10:
        raise DataError("no saturated colour found in the calibration frame/region: cannot estimate the target colour")
    small = cv2.resize(img, (max(1, W // 4), max(1, H // 4)), interpolation=cv2.INTER_AREA)
    best: Calibration | None = None
    for peak in _hue_peaks(sat[:, 0]):
        rng = _range_from_pixels(sat, peak)
        if rng is None:
            continue
        score, nb = _blob_score(small, rng, n_targets)
        if click is not None or roi is not None:
            score += 1.0 if best is None else 0.0  # the hinted region's dominant hue first
        if best is None or score > best.score:
            best = Calibration(rng, peak, nb, score)
    if best is None:
        raise DataError("no dominant target colour found in the calibration frame")
    return best


def calibrate_hsv(frame: np.ndarray, roi: Sequence[int] | None = None, click: Sequence[int] | None = None,
                  n_targets: int = 3) -> HSVRange:
    """Shortcut of :func:`calibrate` returning only the :class:`HSVRange`."""
    return calibrate(frame, roi=roi, click=click, n_targets=n_targets).hsv
