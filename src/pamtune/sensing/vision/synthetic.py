"""Synthetic camera frames of the 1-DoF arm at known joint angles (tests, demos, benchmarks).

The scene reproduces the thesis bench (section 5.3.2): three green targets on the shoulder,
elbow and hand, joined by drawn links, seen by a 1280x720 camera.  Targets and links are drawn
on a supersampled canvas and box-filtered down, so edges are anti-aliased and the true centroid
of every disc is the joint position to well under 0.01 px.  A point ``v`` of the output image is
drawn at ``(v + 0.5) * ss - 0.5`` on the ``ss`` times larger canvas; drawing at ``v * ss``
instead would shift every centroid by ``(ss - 1) / (2 ss)`` px.

Coordinates are image pixels (x right, y down, pixel centres at integers).  Angles:

- ``orientation_deg``: direction of the upper arm (shoulder -> elbow), counter-clockwise from
  +x as seen on screen.
- elbow angle: the interior angle at the elbow between elbow->shoulder and elbow->hand,
  0..180 deg (180 = straight arm).
- signed angle: the counter-clockwise (on screen) angle from elbow->shoulder to elbow->hand,
  in (-180, 180]; its sign is ``bend_sign``.

Degradations: Gaussian blur, additive Gaussian noise, a linear lighting gradient, partial
occlusion of one target by a grey card, and extra green "distractor" discs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import cv2
import numpy as np

LABELS = ("shoulder", "elbow", "hand")

_SHIFT = 8  # fixed-point bits for cv2 drawing


@dataclass(frozen=True)
class ArmScene:
    """Geometry and appearance of a synthetic arm scene.

    Parameters
    ----------
    width, height : int
        Image size in px (default 1280x720, the thesis's 720p webcam).
    upper_len_px, fore_len_px : float
        Shoulder-elbow and elbow-hand link lengths in px.
    orientation_deg : float
        Direction of the upper arm (shoulder -> elbow), CCW from +x on screen.
    bend_sign : int
        +1 or -1: the side the forearm folds to (sign of the signed elbow angle).
    shoulder_px : tuple of float, optional
        Shoulder position; ``None`` centres the arm's bounding box in the image.
    target_radius_px : float
        Radius of the target discs.
    target_bgr, link_bgr, background_bgr : tuple of int
        Colours (BGR).
    link_width_px : float
        Width of the drawn links.
    supersample : int
        Supersampling factor ``ss`` of the anti-aliased rendering.
    blur_sigma_px : float
        Gaussian blur sigma (0 = none).
    noise_std : float
        Additive Gaussian noise, in grey levels (0..255 scale).
    gradient : float
        Lighting gradient: the gain goes linearly from ``1 - gradient`` to ``1 + gradient``
        across the image along ``gradient_deg``.
    gradient_deg : float
        Direction of the lighting gradient.
    occlusion : float
        Fraction (0..1) of the diameter of ``occluded_target`` hidden by a grey card.
    occluded_target : str
        ``"shoulder"``, ``"elbow"`` or ``"hand"``.
    occlusion_deg : float
        Side the card comes from, relative to the link direction: 0 = along the link (the
        centroid shifts along the link and the angle barely changes), 90 = from the side
        (worst case for the angle).
    extra_targets : tuple of (x, y)
        Extra green discs (distractors) at these positions.
    clutter : bool
        Draw a few non-green shapes (red, blue, yellow) in the background.
    """

    width: int = 1280
    height: int = 720
    upper_len_px: float = 220.0
    fore_len_px: float = 200.0
    orientation_deg: float = 0.0
    bend_sign: int = 1
    shoulder_px: tuple[float, float] | None = None
    target_radius_px: float = 14.0
    target_bgr: tuple[int, int, int] = (60, 200, 50)
    link_bgr: tuple[int, int, int] = (70, 70, 80)
    background_bgr: tuple[int, int, int] = (150, 150, 145)
    link_width_px: float = 10.0
    supersample: int = 4
    blur_sigma_px: float = 0.0
    noise_std: float = 0.0
    gradient: float = 0.0
    gradient_deg: float = 0.0
    occlusion: float = 0.0
    occluded_target: str = "hand"
    occlusion_deg: float = 90.0
    extra_targets: tuple[tuple[float, float], ...] = ()
    clutter: bool = False

    def with_(self, **kw) -> "ArmScene":
        """Return a copy with some fields replaced."""
        return replace(self, **kw)


@dataclass
class SyntheticFrame:
    """One rendered frame and its ground truth.

    Attributes
    ----------
    image : numpy.ndarray
        BGR uint8 image, shape (height, width, 3).
    points : dict
        True joint positions ``{"shoulder": (x, y), "elbow": ..., "hand": ...}`` in px.
    angle_deg : float
        True interior elbow angle, 0..180 deg.
    signed_angle_deg : float
        True signed elbow angle, (-180, 180] deg.
    """

    image: np.ndarray
    points: dict[str, tuple[float, float]]
    angle_deg: float
    signed_angle_deg: float
    extra: dict = field(default_factory=dict)


def arm_points(scene: ArmScene, elbow_angle_deg: float) -> dict[str, np.ndarray]:
    """Joint positions of the arm at a given interior elbow angle.

    Parameters
    ----------
    scene : ArmScene
        Scene geometry.
    elbow_angle_deg : float
        Interior elbow angle in degrees, 0..180.

    Returns
    -------
    dict
        ``{"shoulder", "elbow", "hand"}`` -> float64 arrays ``(x, y)`` in image px.
    """
    a = math.radians(scene.orientation_deg)
    phi = math.radians(scene.bend_sign * float(elbow_angle_deg))
    # screen (y up) directions, then flip y for image coordinates
    up = np.array([math.cos(a), -math.sin(a)])
    b = a + math.pi + phi
    fore = np.array([math.cos(b), -math.sin(b)])
    s = np.zeros(2)
    e = s + scene.upper_len_px * up
    h = e + scene.fore_len_px * fore
    if scene.shoulder_px is None:
        pts = np.stack([s, e, h])
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        off = np.array([(scene.width - 1) / 2.0, (scene.height - 1) / 2.0]) - centre
    else:
        off = np.asarray(scene.shoulder_px, dtype=float)
    return {"shoulder": s + off, "elbow": e + off, "hand": h + off}


def points_in_frame(scene: ArmScene, points: dict[str, np.ndarray], margin_px: float | None = None) -> bool:
    """True when every target disc lies fully inside the image (with ``margin_px``)."""
    m = scene.target_radius_px + 1.0 if margin_px is None else margin_px
    for p in points.values():
        if not (m <= p[0] <= scene.width - 1 - m and m <= p[1] <= scene.height - 1 - m):
            return False
    return True


def true_angles(points: dict[str, Sequence[float]]) -> tuple[float, float]:
    """Interior and signed elbow angle (deg) of labelled points (same convention as the tracker)."""
    s, e, h = (np.asarray(points[k], dtype=float) for k in LABELS)
    u, v = s - e, h - e
    cross_img = u[0] * v[1] - u[1] * v[0]
    dot = float(u @ v)
    signed = math.degrees(math.atan2(-cross_img, dot))
    return abs(signed), signed


def _fp(v: float, ss: int) -> int:
    """Fixed-point supersampled coordinate of output-image coordinate ``v``."""
    return int(round(((v + 0.5) * ss - 0.5) * (1 << _SHIFT)))


def _local_alpha(scene: ArmScene, alpha: np.ndarray, pts: np.ndarray, pad: float, draw) -> None:
    """Draw a shape on a supersampled canvas covering only its bounding box and max it into
    the full-resolution coverage ``alpha`` (float32 0..1).

    ``draw(canvas, fp)`` draws with ``fp(x, y)`` -> fixed-point canvas coordinates.
    """
    ss = scene.supersample
    H, W = alpha.shape
    x0 = max(0, int(math.floor(pts[:, 0].min() - pad)) - 1)
    y0 = max(0, int(math.floor(pts[:, 1].min() - pad)) - 1)
    x1 = min(W, int(math.ceil(pts[:, 0].max() + pad)) + 2)
    y1 = min(H, int(math.ceil(pts[:, 1].max() + pad)) + 2)
    if x1 <= x0 or y1 <= y0:
        return
    big = np.zeros(((y1 - y0) * ss, (x1 - x0) * ss), np.uint8)
    draw(big, lambda x, y: (_fp(x - x0, ss), _fp(y - y0, ss)))
    if ss > 1:
        small = cv2.resize(big, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    else:
        small = big
    np.maximum(alpha[y0:y1, x0:x1], small.astype(np.float32) / 255.0, out=alpha[y0:y1, x0:x1])


def _coverage_discs(scene: ArmScene, centres: Iterable[Sequence[float]], radius: float) -> np.ndarray:
    ss = scene.supersample
    alpha = np.zeros((scene.height, scene.width), np.float32)
    r = int(round(radius * ss * (1 << _SHIFT)))
    for c in centres:
        c = np.asarray(c, float).reshape(1, 2)
        _local_alpha(scene, alpha, c, radius + 1, lambda big, fp, c=c: cv2.circle(
            big, fp(c[0, 0], c[0, 1]), r, 255, -1, cv2.LINE_8, _SHIFT))
    return alpha


def _coverage_links(scene: ArmScene, segments: Iterable[tuple[Sequence[float], Sequence[float]]]) -> np.ndarray:
    ss = scene.supersample
    alpha = np.zeros((scene.height, scene.width), np.float32)
    t = max(1, int(round(scene.link_width_px * ss)))
    for a, b in segments:
        seg = np.array([a, b], float)
        _local_alpha(scene, alpha, seg, scene.link_width_px, lambda big, fp, seg=seg: cv2.line(
            big, fp(*seg[0]), fp(*seg[1]), 255, t, cv2.LINE_8, _SHIFT))
    return alpha


def _composite(img: np.ndarray, alpha: np.ndarray, bgr: Sequence[int]) -> None:
    """``img = img * (1 - alpha) + bgr * alpha``, only inside the bounding box of ``alpha > 0``."""
    x, y, w, h = cv2.boundingRect((alpha > 0).view(np.uint8))
    if w == 0 or h == 0:
        return
    a = alpha[y:y + h, x:x + w, None]
    roi = img[y:y + h, x:x + w]
    roi *= 1.0 - a
    roi += a * np.asarray(bgr, np.float32)


def _background(scene: ArmScene, rng: np.random.Generator) -> np.ndarray:
    img = np.full((scene.height, scene.width, 3), scene.background_bgr, np.float32)
    if scene.clutter:
        shapes = [((20, 30, 200), (0.08, 0.1, 0.16, 0.3)), ((200, 80, 30), (0.8, 0.65, 0.95, 0.9)),
                  ((30, 200, 220), (0.82, 0.05, 0.97, 0.2))]
        for bgr, (x0, y0, x1, y1) in shapes:
            cv2.rectangle(img, (int(x0 * scene.width), int(y0 * scene.height)),
                          (int(x1 * scene.width), int(y1 * scene.height)), bgr, -1)
    return img


def _finish(scene: ArmScene, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    if scene.gradient:
        g = math.radians(scene.gradient_deg)
        x = (np.arange(scene.width, dtype=np.float32) - (scene.width - 1) / 2) / scene.width
        y = (np.arange(scene.height, dtype=np.float32) - (scene.height - 1) / 2) / scene.height
        ramp = 2.0 * (math.cos(g) * x[None, :] - math.sin(g) * y[:, None])
        ramp /= max(1e-9, float(np.abs(ramp).max()))
        img *= (1.0 + scene.gradient * ramp)[..., None]
    if scene.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), scene.blur_sigma_px)
    if scene.noise_std > 0:
        img += rng.normal(0.0, scene.noise_std, img.shape).astype(np.float32)
    np.maximum(img, 0.0, out=img)
    return cv2.convertScaleAbs(img)  # round, saturate to 0..255


def _occluder(scene: ArmScene, img: np.ndarray, centre: Sequence[float], toward: Sequence[float]) -> None:
    """Grey card hiding ``scene.occlusion`` of the disc's diameter, coming from the direction
    ``occlusion_deg`` away from the link to ``toward``."""
    f = float(np.clip(scene.occlusion, 0.0, 1.0))
    if f <= 0:
        return
    c = np.asarray(centre, float)
    d = c - np.asarray(toward, float)
    n = np.linalg.norm(d)
    d = d / n if n > 0 else np.array([1.0, 0.0])
    t = math.radians(scene.occlusion_deg)
    d = np.array([d[0] * math.cos(t) - d[1] * math.sin(t), d[0] * math.sin(t) + d[1] * math.cos(t)])
    p = np.array([-d[1], d[0]])
    r = scene.target_radius_px
    edge = r * (1.0 - 2.0 * f)  # card edge offset from the centre along d
    big = 3.0 * r
    quad = np.array([c + d * edge + p * big, c + d * (edge + big) + p * big,
                     c + d * (edge + big) - p * big, c + d * edge - p * big])
    alpha = _coverage_poly(scene, quad)
    _composite(img, alpha, (128, 128, 128))


def _coverage_poly(scene: ArmScene, quad: np.ndarray) -> np.ndarray:
    alpha = np.zeros((scene.height, scene.width), np.float32)
    quad = np.asarray(quad, float)

    def draw(big, fp):
        cv2.fillPoly(big, [np.array([fp(x, y) for x, y in quad], np.int32)], 255, cv2.LINE_8, _SHIFT)

    _local_alpha(scene, alpha, quad, 1.0, draw)
    return alpha


def render_arm(scene: ArmScene, elbow_angle_deg: float, seed: int | None = None) -> SyntheticFrame:
    """Render the arm with three coloured targets at a known elbow angle.

    Parameters
    ----------
    scene : ArmScene
        Geometry and appearance.
    elbow_angle_deg : float
        Interior elbow angle (deg), 0..180.
    seed : int, optional
        Seed of the noise generator.

    Returns
    -------
    SyntheticFrame
        Image and ground truth.
    """
    rng = np.random.default_rng(seed)
    pts = arm_points(scene, elbow_angle_deg)
    img = _background(scene, rng)
    links = _coverage_links(scene, [(pts["shoulder"], pts["elbow"]), (pts["elbow"], pts["hand"])])
    _composite(img, links, scene.link_bgr)
    centres = [pts[k] for k in LABELS] + [np.asarray(p, float) for p in scene.extra_targets]
    discs = _coverage_discs(scene, centres, scene.target_radius_px)
    _composite(img, discs, scene.target_bgr)
    if scene.occlusion > 0:
        k = scene.occluded_target
        other = pts["elbow"] if k != "elbow" else pts["shoulder"]
        _occluder(scene, img, pts[k], other)
    image = _finish(scene, img, rng)
    ang, signed = true_angles(pts)
    return SyntheticFrame(image, {k: (float(v[0]), float(v[1])) for k, v in pts.items()}, ang, signed)


def _marker_image(dictionary_name: str, marker_id: int, cells_px: int) -> np.ndarray:
    """Marker bitmap with a one-cell white quiet zone; each cell ``cells_px`` px."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary_name))
    n_cells = d.markerSize + 2
    m = cv2.aruco.generateImageMarker(d, int(marker_id), n_cells * cells_px)
    return cv2.copyMakeBorder(m, cells_px, cells_px, cells_px, cells_px, cv2.BORDER_CONSTANT, value=255)


def render_aruco_arm(scene: ArmScene, elbow_angle_deg: float, marker_px: float = 64.0,
                     dictionary: str = "DICT_4X4_50", ids: Sequence[int] = (0, 1, 2),
                     seed: int | None = None) -> SyntheticFrame:
    """Render the arm with ArUco markers (ids ``ids`` = shoulder, elbow, hand) at the joints.

    Parameters
    ----------
    scene : ArmScene
        Geometry and appearance (colours of targets are unused).
    elbow_angle_deg : float
        Interior elbow angle (deg).
    marker_px : float
        Side of the black marker square in px (OpenCV misses markers under about 50 px).
    dictionary : str
        Name of a predefined ``cv2.aruco`` dictionary.
    ids : sequence of int
        Marker ids of shoulder, elbow and hand.
    seed : int, optional
        Seed of the noise generator.
    """
    rng = np.random.default_rng(seed)
    pts = arm_points(scene, elbow_angle_deg)
    ss = scene.supersample
    img = _background(scene, rng)
    links = _coverage_links(scene, [(pts["shoulder"], pts["elbow"]), (pts["elbow"], pts["hand"])])
    _composite(img, links, scene.link_bgr)
    gray = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_BGR2GRAY)
    big = cv2.resize(gray, (scene.width * ss, scene.height * ss), interpolation=cv2.INTER_NEAREST)
    cells = 24
    rot = math.radians(scene.orientation_deg)
    for k, mid in zip(LABELS, ids):
        mk = _marker_image(dictionary, mid, cells)
        n_inner = mk.shape[0] / cells - 2  # cells of the black square
        scale = marker_px * ss / (n_inner * cells)
        c_src = (mk.shape[1] - 1) / 2.0
        cx, cy = ((pts[k] + 0.5) * ss - 0.5)
        # rotate by the arm orientation (CCW on screen = negative angle in image coordinates)
        ca, sa = math.cos(-rot) * scale, math.sin(-rot) * scale
        half = 0.75 * mk.shape[0] * scale
        x0, y0 = int(math.floor(cx - half)), int(math.floor(cy - half))
        x1, y1 = int(math.ceil(cx + half)) + 1, int(math.ceil(cy + half)) + 1
        x0c, y0c = max(0, x0), max(0, y0)
        x1c, y1c = min(big.shape[1], x1), min(big.shape[0], y1)
        if x1c <= x0c or y1c <= y0c:
            continue
        M = np.array([[ca, -sa, cx - x0c - (ca * c_src - sa * c_src)],
                      [sa, ca, cy - y0c - (sa * c_src + ca * c_src)]])
        patch = big[y0c:y1c, x0c:x1c]
        cv2.warpAffine(mk, M, (patch.shape[1], patch.shape[0]), dst=patch, flags=cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_TRANSPARENT)
    small = cv2.resize(big, (scene.width, scene.height), interpolation=cv2.INTER_AREA)
    img = cv2.cvtColor(small, cv2.COLOR_GRAY2BGR).astype(np.float32)
    if scene.occlusion > 0:
        k = scene.occluded_target
        other = pts["elbow"] if k != "elbow" else pts["shoulder"]
        _occluder(scene.with_(target_radius_px=marker_px / 2), img, pts[k], other)
    image = _finish(scene, img, rng)
    ang, signed = true_angles(pts)
    return SyntheticFrame(image, {k: (float(v[0]), float(v[1])) for k, v in pts.items()}, ang, signed,
                          extra={"ids": tuple(int(i) for i in ids), "dictionary": dictionary})


def sweep(scene: ArmScene, angles_deg: Iterable[float], aruco: bool = False, seed: int = 0,
          **kw) -> Iterator[SyntheticFrame]:
    """Render one frame per elbow angle (a motion sequence with a fixed scene)."""
    for i, a in enumerate(angles_deg):
        if aruco:
            yield render_aruco_arm(scene, a, seed=seed + i, **kw)
        else:
            yield render_arm(scene, a, seed=seed + i)


def write_video(path: str | Path, frames: Iterable[np.ndarray], fps: float = 30.0,
                fourcc: str = "MJPG") -> Path:
    """Write BGR frames to a video file.

    ``MJPG`` in an ``.avi`` container (what a webcam delivers) and ``mp4v`` in ``.mp4`` both
    work in the ``opencv-python-headless`` wheel.

    Raises
    ------
    pamtune.errors.ConfigError
        If no writer can be opened for this path/codec.
    """
    from ...errors import ConfigError

    path = Path(path)
    writer = None
    n = 0
    try:
        for f in frames:
            if writer is None:
                h, w = f.shape[:2]
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), float(fps), (w, h))
                if not writer.isOpened():
                    raise ConfigError("fourcc", fourcc, "a codec the installed OpenCV can write (MJPG .avi, mp4v .mp4)")
            writer.write(f)
            n += 1
    finally:
        if writer is not None:
            writer.release()
    if n == 0:
        raise ConfigError("frames", "[]", "at least one frame")
    return path


def read_video(path: str | Path) -> list[np.ndarray]:
    """Read every frame of a video file (BGR uint8)."""
    from ...errors import DataError

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise DataError(f"cannot open video {path}")
    out = []
    try:
        while True:
            ok, f = cap.read()
            if not ok:
                break
            out.append(f)
    finally:
        cap.release()
    return out


def write_frames(folder: str | Path, frames: Iterable[np.ndarray], ext: str = ".png") -> list[Path]:
    """Write frames as ``frame_000000.png`` ... into ``folder`` (created if needed)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, f in enumerate(frames):
        p = folder / f"frame_{i:06d}{ext}"
        if not cv2.imwrite(str(p), f):
            raise OSError(f"cannot write {p}")
        paths.append(p)
    return paths
