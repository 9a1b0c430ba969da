"""Benchmark of the camera joint-angle tracker (issue 7): speed, accuracy, labelling.

Prints Markdown tables (or one JSON object with ``--json``):

1. ms per 1280x720 frame on one core (``cv2.setNumThreads(1)``), median and p95, with and
   without a JPEG decode, for colour targets and ArUco markers;
2. angle error (RMS, max) on clean synthetic frames over the full pose range;
3. accuracy against noise, blur, lighting gradient and occlusion levels;
4. the naive "nearest to the shoulder is the elbow" labelling vs the link-length labelling at
   small elbow angles (fraction of frames with a wrong angle).

Usage::

    .venv/bin/python benchmarks/bench_tracker.py [--quick] [--json]
"""
from __future__ import annotations

import argparse
import math
import platform
import time

import cv2
import numpy as np

from pamtune.sensing.vision import ColorTracker, TrackerConfig, elbow_angles, naive_labels
from pamtune.sensing.vision.aruco import ArucoTracker
from pamtune.sensing.vision.synthetic import ArmScene, render_arm, render_aruco_arm

LINKS = (220.0, 200.0)


def _timeit(fn, n: int) -> tuple[float, float]:
    for _ in range(10):
        fn()
    ts = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn()
        ts[i] = time.perf_counter() - t0
    return float(np.median(ts) * 1e3), float(np.percentile(ts, 95) * 1e3)


def bench_speed(n: int) -> list[dict]:
    cv2.setNumThreads(1)
    rows = []
    scene = ArmScene(orientation_deg=25, clutter=True, noise_std=2.0, gradient=0.15)
    img = render_arm(scene, 75, seed=0).image
    ar_img = render_aruco_arm(scene.with_(clutter=False), 75, seed=0).image
    jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1]
    ar_jpg = cv2.imencode(".jpg", ar_img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1]
    trk = ColorTracker(TrackerConfig(link_lengths_px=LINKS))
    assert trk.process(img).ok
    cases = [
        ("color", "no", lambda: trk.process(img)),
        ("color", "yes", lambda: trk.process(cv2.imdecode(jpg, cv2.IMREAD_COLOR))),
    ]
    for ds in (1, 2):
        at = ArucoTracker(TrackerConfig(link_lengths_px=LINKS), downscale=ds)
        assert at.process(ar_img).ok
        cases += [(f"aruco (downscale {ds})", "no", lambda at=at: at.process(ar_img)),
                  (f"aruco (downscale {ds})", "yes", lambda at=at: at.process(cv2.imdecode(ar_jpg, cv2.IMREAD_COLOR)))]
    cases.append(("JPEG decode only", "yes", lambda: cv2.imdecode(jpg, cv2.IMREAD_COLOR)))
    for name, dec, fn in cases:
        med, p95 = _timeit(fn, n)
        rows.append({"targets": name, "jpeg_decode": dec, "median_ms": med, "p95_ms": p95})
    return rows


def _err(a: float, b: float) -> float:
    return a - b


def bench_clean(step: float) -> dict:
    errs, n_ok, n = [], 0, 0
    errs_links_only, n_ok_lo = [], 0
    for o in (0, 40, 100, 170, 230, 310):
        for bend in (1, -1):
            scene = ArmScene(orientation_deg=o, bend_sign=bend)
            for a in np.arange(10.0, 180.01, step):
                f = render_arm(scene, a)
                n += 1
                r = ColorTracker(TrackerConfig(link_lengths_px=LINKS, bend_sign=bend)).process(f.image)
                if r.ok:
                    n_ok += 1
                    errs.append(_err(r.angle_deg, f.angle_deg))
                r2 = ColorTracker(TrackerConfig(link_lengths_px=LINKS)).process(f.image)
                if r2.ok:
                    n_ok_lo += 1
                    errs_links_only.append(_err(r2.angle_deg, f.angle_deg))
    e, e2 = np.array(errs), np.array(errs_links_only)
    return {"frames": n, "ok_fraction": n_ok / n, "rms_deg": float(np.sqrt(np.mean(e ** 2))),
            "max_abs_deg": float(np.abs(e).max()),
            "links_only_ok_fraction": n_ok_lo / n, "links_only_rms_deg": float(np.sqrt(np.mean(e2 ** 2))),
            "links_only_max_abs_deg": float(np.abs(e2).max())}


def bench_degraded(n_angles: int) -> list[dict]:
    rows = []
    levels = ([("noise_std", v) for v in (2.0, 5.0, 10.0, 20.0)]
              + [("blur_sigma_px", v) for v in (1.0, 2.0, 4.0)]
              + [("gradient", v) for v in (0.3, 0.6)]
              + [("occlusion", v) for v in (0.2, 0.4, 0.6)])
    rng = np.random.default_rng(3)
    poses = [(float(rng.uniform(0, 360)), float(rng.uniform(15, 180))) for _ in range(n_angles)]
    for key, val in [("clean", 0.0)] + levels:
        errs, n_ok, confs = [], 0, []
        for i, (o, a) in enumerate(poses):
            scene = ArmScene(orientation_deg=o) if key == "clean" else ArmScene(orientation_deg=o, **{key: val})
            f = render_arm(scene, a, seed=i)
            r = ColorTracker(TrackerConfig(link_lengths_px=LINKS, bend_sign=1)).process(f.image)
            confs.append(r.confidence)
            if r.ok:
                n_ok += 1
                errs.append(r.angle_deg - f.angle_deg)
        e = np.array(errs)
        rows.append({"degradation": key, "level": val, "ok_fraction": n_ok / len(poses),
                     "rms_deg": float(np.sqrt(np.mean(e ** 2))) if errs else math.nan,
                     "max_abs_deg": float(np.abs(e).max()) if errs else math.nan,
                     "mean_confidence": float(np.mean(confs))})
    return rows


def bench_labelling(per_bin: int) -> list[dict]:
    bins = [(10, 30), (30, 50), (50, 63), (63, 90), (90, 180)]
    rows = []
    rng = np.random.default_rng(5)
    for lo, hi in bins:
        wrong_naive = wrong_ours = flagged = 0
        for _ in range(per_bin):
            a = float(rng.uniform(lo, hi))
            o = float(rng.uniform(0, 360))
            f = render_arm(ArmScene(orientation_deg=o), a)
            r = ColorTracker(TrackerConfig(link_lengths_px=LINKS)).process(f.image)
            if len(r.centroids) != 3:
                wrong_naive += 1
                wrong_ours += 1
                continue
            sx, sy = f.points["shoulder"]
            s_idx = int(np.argmin(np.hypot(r.centroids[:, 0] - sx, r.centroids[:, 1] - sy)))
            s, e, h = naive_labels(r.centroids, s_idx)
            if abs(elbow_angles(r.centroids[s], r.centroids[e], r.centroids[h])[0] - a) > 1.0:
                wrong_naive += 1
            if r.ok:
                wrong_ours += abs(r.angle_deg - a) > 1.0
            else:
                flagged += 1
        rows.append({"elbow_angle_deg": f"{lo}-{hi}", "frames": per_bin,
                     "naive_wrong": wrong_naive / per_bin, "ours_wrong": wrong_ours / per_bin,
                     "ours_flagged_ambiguous": flagged / per_bin})
    return rows


def _md(rows: list[dict], fmt: dict | None = None) -> str:
    if not rows:
        return ""
    keys = list(rows[0])
    out = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        cells = []
        for k in keys:
            v = r[k]
            cells.append(f"{v:.3f}" if isinstance(v, float) else str(v))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames (about 10 s)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args()
    n_time = 100 if a.quick else 500
    res = {
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "opencv": cv2.__version__, "threads": 1},
        "speed": bench_speed(n_time),
        "clean": bench_clean(10.0 if a.quick else 2.5),
        "degraded": bench_degraded(10 if a.quick else 40),
        "labelling": bench_labelling(10 if a.quick else 60),
    }
    if a.json:
        from pamtune.cli._common import print_json

        print_json(res)  # strict JSON (NaN -> null)
        return
    print(f"## Tracker benchmark ({res['machine']['processor']}, OpenCV {cv2.__version__}, 1 thread)\n")
    print("### Speed, 1280x720 frame\n")
    print(_md(res["speed"]) + "\n")
    c = res["clean"]
    print("### Clean synthetic frames, elbow 10..180 deg, 6 orientations x 2 bend sides\n")
    print(_md([{"labelling prior": "links + bend side", "ok_fraction": c["ok_fraction"], "rms_deg": c["rms_deg"],
                "max_abs_deg": c["max_abs_deg"]},
               {"labelling prior": "links only (isolated frames)", "ok_fraction": c["links_only_ok_fraction"],
                "rms_deg": c["links_only_rms_deg"], "max_abs_deg": c["links_only_max_abs_deg"]}]) + "\n")
    print("### Degraded frames (random poses, elbow 15..180 deg)\n")
    print(_md(res["degraded"]) + "\n")
    print("### Labelling: naive (nearest to shoulder = elbow) vs link-length consistency, isolated frames\n")
    print(_md(res["labelling"]))


if __name__ == "__main__":
    main()
