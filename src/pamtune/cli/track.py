"""``pamtune track``: camera joint-angle sensing (thesis 5.3.2), streamed and recorded.

Reads frames from a camera, a video file or a folder of frames, tracks the three targets
(green discs or ArUco markers), and for every frame

- prints ``seq, time, angle, confidence, status`` (text mode; ``--quiet`` to silence),
- sends a datagram to ``--stream udp://HOST:PORT`` (format: :mod:`pamtune.sensing.stream`),
- appends a row to ``--csv``.

Lost targets, ambiguous blobs and missing frames are flagged in every output (angle NaN /
empty) and status changes are reported on stderr; an unavailable camera or bad source is a
one-line error (exit 2).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Any

from ..errors import ConfigError
from ._common import add_json_flag, print_json

CSV_COLUMNS = ["seq", "frame", "t_wall", "t_mono", "t_source", "angle_deg", "angle_raw_deg", "signed_angle_deg",
               "angle_guess_deg", "confidence", "status", "n_targets", "shoulder_x", "shoulder_y", "elbow_x",
               "elbow_y", "hand_x", "hand_y", "proc_ms", "reason"]


def register(subparsers: Any) -> None:
    """Add the ``track`` sub-command."""
    p = subparsers.add_parser(
        "track", help="track the arm's elbow angle from a camera/video/frames and stream it",
        description="Track three targets (shoulder, elbow, hand) and report the elbow angle per frame; "
                    "stream it over UDP and/or record it to CSV.")
    p.add_argument("--source", default="0",
                   help="camera index (0, 1, ...), video file, or folder of PNG/JPG frames (default 0)")
    p.add_argument("--targets", choices=("color", "aruco"), default="color", help="target type (default color)")
    p.add_argument("--hsv", default=None,
                   help="target colour 'HLO,SLO,VLO:HHI,SHI,VHI' (OpenCV HSV, H 0..179), or 'auto' to "
                        "calibrate on the first frame (default: green 40,70,40:85,255,255)")
    p.add_argument("--links", default=None, metavar="L1,L2",
                   help="shoulder-elbow and elbow-hand lengths in px (default: learned while the arm moves)")
    p.add_argument("--shoulder", default=None, metavar="X,Y", help="known shoulder position in px")
    p.add_argument("--bend-sign", type=int, choices=(-1, 0, 1), default=0,
                   help="side the elbow bends to (sign of the signed angle); 0 = learn (default)")
    p.add_argument("--kalman", action="store_true", help="smooth the angle (constant-velocity Kalman filter)")
    p.add_argument("--accept-extra-blobs", action="store_true",
                   help="report ok with more than 3 blobs when the labelling is clearly decisive")
    p.add_argument("--aruco-dict", default="DICT_4X4_50", help="ArUco dictionary (default DICT_4X4_50)")
    p.add_argument("--aruco-ids", default="0,1,2", help="marker ids of shoulder, elbow, hand (default 0,1,2)")
    p.add_argument("--stream", default=None, metavar="udp://HOST:PORT", help="send every sample as a UDP datagram")
    p.add_argument("--csv", default=None, metavar="PATH", help="record every frame to this CSV file")
    p.add_argument("--show", action="store_true", help="show the annotated video (needs a display and GUI OpenCV)")
    p.add_argument("--max-frames", type=int, default=None, metavar="N", help="stop after N frames")
    p.add_argument("--fps", type=float, default=30.0, help="camera frame rate / nominal rate of a frame folder")
    p.add_argument("--quiet", action="store_true", help="no per-frame lines on stdout")
    add_json_flag(p)
    p.set_defaults(func=run)


def _floats(text: str | None, n: int, field: str, allowed: str) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        v = tuple(float(x) for x in str(text).split(","))
    except ValueError:
        raise ConfigError(field, text, allowed) from None
    if len(v) != n or not all(math.isfinite(x) for x in v):
        raise ConfigError(field, text, allowed)
    return v


def _display_available() -> tuple[bool, str]:
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False, "no display (DISPLAY/WAYLAND_DISPLAY not set)"
    import cv2

    try:
        cv2.namedWindow("pamtune track", cv2.WINDOW_NORMAL)
    except cv2.error:
        return False, "this OpenCV build has no GUI support (opencv-python-headless); install opencv-python"
    return True, ""


def _annotate(frame: Any, r: Any) -> Any:
    import cv2

    img = frame.copy()
    pts = r.points
    colours = {"shoulder": (255, 0, 0), "elbow": (0, 0, 255), "hand": (0, 255, 255)}
    if {"shoulder", "elbow", "hand"} <= pts.keys():
        p = [tuple(int(round(c)) for c in pts[k]) for k in ("shoulder", "elbow", "hand")]
        cv2.line(img, p[0], p[1], (255, 255, 255), 2)
        cv2.line(img, p[1], p[2], (255, 255, 255), 2)
    for (x, y), lab in zip(r.centroids, r.labels):
        cv2.circle(img, (int(round(x)), int(round(y))), 6, colours.get(lab, (128, 128, 128)), 2)
    txt = f"#{r.seq} {r.status} {r.angle_deg:.1f} deg conf {r.confidence:.2f}"
    cv2.putText(img, txt, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 3)
    cv2.putText(img, txt, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 1)
    return img


def _fmt(v: float, nd: int = 4) -> str:
    return "" if not math.isfinite(v) else f"{v:.{nd}f}"


def run(args: argparse.Namespace) -> int:
    """Run the tracker on the source; return 0 (a source that ends is not an error)."""
    import csv

    import numpy as np

    from ..sensing.stream import AngleStreamSender, parse_udp_url
    from ..sensing.vision.sources import open_source
    from ..sensing.vision.tracker import DEFAULT_HSV, ColorTracker, HSVRange, TrackerConfig

    links = _floats(args.links, 2, "--links", "two positive lengths in px, e.g. 220,200")
    if links is not None and min(links) <= 0:
        raise ConfigError("--links", args.links, "two positive lengths in px, e.g. 220,200")
    shoulder = _floats(args.shoulder, 2, "--shoulder", "a pixel position X,Y, e.g. 400,360")
    if args.max_frames is not None and args.max_frames < 1:
        raise ConfigError("--max-frames", args.max_frames, "a positive integer")
    auto_hsv = isinstance(args.hsv, str) and args.hsv.strip().lower() == "auto"
    hsv = DEFAULT_HSV if (args.hsv is None or auto_hsv) else HSVRange.parse(args.hsv)
    ids = _floats(args.aruco_ids, 3, "--aruco-ids", "three marker ids, e.g. 0,1,2")
    host_port = parse_udp_url(args.stream) if args.stream else None

    cfg = TrackerConfig(hsv=hsv, link_lengths_px=links, shoulder_px=shoulder, bend_sign=args.bend_sign,  # type: ignore[arg-type]
                        kalman=args.kalman, accept_extra_blobs=args.accept_extra_blobs)
    if args.targets == "aruco":
        from ..sensing.vision.aruco import ArucoTracker

        tracker: Any = ArucoTracker(cfg, args.aruco_dict, tuple(int(i) for i in ids))  # type: ignore[union-attr]
    else:
        tracker = None  # built after the optional colour calibration

    source = open_source(args.source, fps=args.fps)  # raises ConfigError/DataError for bad sources
    sender = AngleStreamSender(*host_port) if host_port else None
    show = False
    if args.show:
        show, why = _display_available()
        if not show:
            print(f"pamtune track: --show ignored: {why}", file=sys.stderr)

    csv_file = open(args.csv, "w", newline="") if args.csv else None
    writer = csv.writer(csv_file) if csv_file else None
    if writer:
        writer.writerow(CSV_COLUMNS)
    counts = {"ok": 0, "lost": 0, "ambiguous": 0, "no_frame": 0}
    events: list[dict[str, Any]] = []
    ms: list[float] = []
    angles: list[float] = []
    last: Any = None
    prev_status = None
    n = 0
    verbose_text = not args.json and not args.quiet
    try:
        with source:
            for fr in source:
                if args.max_frames is not None and n >= args.max_frames:
                    break
                if tracker is None:
                    if auto_hsv and fr.image is not None:
                        from ..sensing.vision.calibrate import calibrate

                        cal = calibrate(fr.image)
                        cfg.hsv = cal.hsv
                        print(f"pamtune track: calibrated target colour {cal.hsv} (hue peak {cal.hue_peak}, "
                              f"{cal.n_blobs} blob(s))", file=sys.stderr)
                    if not auto_hsv or fr.image is not None:
                        tracker = ColorTracker(cfg)
                if tracker is None:  # auto-calibration still waiting for a first real frame
                    from ..sensing.vision.tracker import STATUS_NO_FRAME, TrackResult

                    r = TrackResult(n, fr.t_wall, fr.t_mono, math.nan, math.nan, math.nan, math.nan, 0.0,
                                    STATUS_NO_FRAME, reason="no frame from the source")
                else:
                    r = tracker.process(fr.image, fr.t_wall, fr.t_mono, fr.t_source)
                n += 1
                last = r
                counts[r.status] += 1
                ms.append(r.proc_ms)
                if r.ok:
                    angles.append(r.angle_deg)
                if sender is not None:
                    sender.send_result(r, filtered=args.kalman)
                if r.status != prev_status:
                    ev = {"seq": r.seq, "frame": fr.index, "status": r.status, "reason": r.reason}
                    if len(events) < 100:
                        events.append(ev)
                    if not args.json and (prev_status is not None or r.status != "ok"):
                        what = {"ok": "tracking", "lost": "targets LOST", "ambiguous": "AMBIGUOUS targets",
                                "no_frame": "NO FRAME"}[r.status]
                        extra = f": {r.reason}" if r.reason else ""
                        print(f"pamtune track: seq {r.seq} ({source.description} frame {fr.index}): {what}{extra}",
                              file=sys.stderr)
                    prev_status = r.status
                p = r.points
                if writer:
                    row = [r.seq, fr.index, f"{r.timestamp:.6f}", f"{r.t_mono:.6f}", f"{fr.t_source:.6f}",
                           _fmt(r.angle_deg), _fmt(r.angle_raw_deg), _fmt(r.signed_angle_deg),
                           _fmt(r.angle_guess_deg), f"{r.confidence:.3f}", r.status, len(r.centroids)]
                    for k in ("shoulder", "elbow", "hand"):
                        row += [_fmt(p[k][0], 3), _fmt(p[k][1], 3)] if k in p else ["", ""]
                    row += [f"{r.proc_ms:.3f}", r.reason]
                    writer.writerow(row)
                    if n % 30 == 0:
                        csv_file.flush()  # type: ignore[union-attr]
                if verbose_text:
                    a = "nan" if not math.isfinite(r.angle_deg) else f"{r.angle_deg:.3f}"
                    print(f"{r.seq} {r.timestamp:.6f} {a} {r.confidence:.3f} {r.status}", flush=True)
                if show and fr.image is not None:
                    import cv2

                    cv2.imshow("pamtune track", _annotate(fr.image, r))
                    if (cv2.waitKey(1) & 0xFF) in (27, ord("q")):
                        break
    except KeyboardInterrupt:
        print("pamtune track: interrupted, finishing", file=sys.stderr)
    finally:
        if csv_file:
            csv_file.close()
        if sender is not None:
            sender.close()
        if show:
            import cv2

            cv2.destroyAllWindows()

    lab = tracker.labeler if tracker is not None else None
    summary: dict[str, Any] = {
        "source": str(args.source), "targets": args.targets, "frames": n, "status_counts": counts,
        "ok_fraction": counts["ok"] / n if n else 0.0,
        "angle_deg": ({"first": angles[0], "last": angles[-1], "min": min(angles), "max": max(angles)}
                      if angles else None),
        "ms_per_frame": ({"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95))} if ms else None),
        "hsv": str(cfg.hsv) if args.targets == "color" else None,
        "link_lengths_px": list(lab.lengths) if lab is not None and lab.lengths is not None else None,
        "csv": args.csv, "stream": args.stream, "events": events,
        "last": last.to_dict() if last is not None else None,
    }
    if args.json:
        print_json(summary)
    else:
        c = ", ".join(f"{k} {v}" for k, v in counts.items())
        t = f"; {summary['ms_per_frame']['median']:.2f} ms/frame median" if ms else ""
        print(f"pamtune track: {n} frame(s) from {source.description}: {c}{t}", file=sys.stderr)
        if n == 0:
            print("pamtune track: the source delivered no frames", file=sys.stderr)
    return 0
