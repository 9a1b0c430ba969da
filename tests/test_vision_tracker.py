"""Colour-target tracker on synthetic frames with known angles."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pamtune.errors import ConfigError, DataError
from pamtune.sensing.vision import (
    ColorTracker, HSVRange, LinkLabeler, TrackerConfig, elbow_angles, naive_labels,
)
from pamtune.sensing.vision.kalman import AngleKalman
from pamtune.sensing.vision.synthetic import ArmScene, arm_points, points_in_frame, render_arm

LINKS = (220.0, 200.0)
ANGLES = [10, 15, 25, 40, 55, 60, 63, 66, 75, 90, 120, 150, 175, 180]


def _check_labels(r, frame, tol_px=1.0):
    pts = r.points
    assert set(pts) == {"shoulder", "elbow", "hand"}
    for k, p in frame.points.items():
        assert math.hypot(pts[k][0] - p[0], pts[k][1] - p[1]) < tol_px, (k, pts[k], p)


@pytest.mark.parametrize("orientation,bend", [(0, 1), (50, -1), (135, 1), (210, -1), (300, 1)])
def test_full_range_known_links_and_bend(orientation, bend):
    """Every pose from 10 to 180 deg, clean frames: ok, error < 0.5 deg, labels right."""
    scene = ArmScene(orientation_deg=orientation, bend_sign=bend)
    errs = []
    for a in ANGLES:
        f = render_arm(scene, a)
        trk = ColorTracker(TrackerConfig(link_lengths_px=LINKS, bend_sign=bend))
        r = trk.process(f.image)
        assert r.status == "ok", (a, r.reason)
        assert abs(r.angle_deg - f.angle_deg) < 0.5
        assert abs((r.signed_angle_deg - f.signed_angle_deg + 180) % 360 - 180) < 0.5
        assert 0.0 <= r.confidence <= 1.0
        _check_labels(r, f)
        errs.append(r.angle_deg - f.angle_deg)
    assert math.sqrt(np.mean(np.square(errs))) < 0.2


@pytest.mark.parametrize("orientation,bend", [(20, 1), (160, -1), (250, 1)])
def test_isolated_frames_links_only_never_silently_wrong(orientation, bend):
    """Lengths known, nothing else: every frame is either right or flagged ambiguous."""
    scene = ArmScene(orientation_deg=orientation, bend_sign=bend)
    n_ok = 0
    for a in np.arange(10.0, 180.1, 5.0):
        f = render_arm(scene, a)
        r = ColorTracker(TrackerConfig(link_lengths_px=LINKS)).process(f.image)
        if r.status == "ok":
            n_ok += 1
            assert abs(r.angle_deg - f.angle_deg) < 0.5, a
        else:
            assert r.status == "ambiguous" and math.isnan(r.angle_deg)
            assert abs(a - 63) < 6  # only near the length tie d(S,H) = L1
    assert n_ok >= 30


def test_naive_labelling_fails_at_small_angles_ours_does_not():
    scene = ArmScene(orientation_deg=30, bend_sign=1)
    f = render_arm(scene, 30.0)
    r = ColorTracker(TrackerConfig(link_lengths_px=LINKS)).process(f.image)
    assert r.ok and abs(r.angle_deg - 30.0) < 0.5
    pts = r.centroids
    s_idx = r.labels.index("shoulder")
    s, e, h = naive_labels(pts, s_idx)
    naive_angle = elbow_angles(pts[s], pts[e], pts[h])[0]
    assert r.labels[e] == "hand"  # the naive rule takes the hand for the elbow here
    assert abs(naive_angle - 30.0) > 20
    # and at a large angle the naive rule agrees
    f2 = render_arm(scene, 120.0)
    r2 = ColorTracker(TrackerConfig(link_lengths_px=LINKS)).process(f2.image)
    s, e, h = naive_labels(r2.centroids, r2.labels.index("shoulder"))
    assert r2.labels[e] == "elbow"


@pytest.mark.parametrize("orientation,bend", [(0, 1), (120, -1)])
def test_sequence_learns_links_and_tracks_through_small_angles(orientation, bend):
    """A motion sequence (fixed shoulder, lengths not given): after learning, every frame ok."""
    o = math.radians(orientation)
    scene = ArmScene(orientation_deg=orientation, bend_sign=bend,
                     shoulder_px=(640.3 - 110 * math.cos(o), 360.2 + 110 * math.sin(o)))
    angles = np.r_[np.linspace(175, 10, 40), np.linspace(10, 175, 40)]
    trk = ColorTracker(TrackerConfig(kalman=False))
    statuses = []
    for i, a in enumerate(angles):
        f = render_arm(scene, a)
        assert points_in_frame(scene, {k: np.asarray(v) for k, v in f.points.items()})
        r = trk.process(f.image, t_source=i / 30)
        statuses.append(r.status)
        if r.ok:
            assert abs(r.angle_deg - f.angle_deg) < 0.5, (i, a)
            _check_labels(r, f)
        else:
            assert r.status == "ambiguous" and "not known yet" in r.reason
    first_ok = statuses.index("ok")
    assert first_ok <= 15
    assert all(s == "ok" for s in statuses[first_ok:])
    assert trk.labeler.lengths == pytest.approx(LINKS, abs=1.0)
    assert trk.labeler.bend_sign == bend


def test_no_targets_and_no_frame():
    trk = ColorTracker()
    blank = np.full((720, 1280, 3), 128, np.uint8)
    r = trk.process(blank)
    assert r.status == "lost" and math.isnan(r.angle_deg) and r.confidence == 0.0
    assert "0 target" in r.reason
    r = trk.process(None)
    assert r.status == "no_frame" and math.isnan(r.angle_deg)
    r = trk.process(np.zeros((720, 1280), np.uint8))  # grey frame: no colour, no crash
    assert r.status == "lost"
    # one target hidden completely
    f = render_arm(ArmScene(occlusion=1.0, occluded_target="hand"), 90)
    r = ColorTracker(TrackerConfig(link_lengths_px=LINKS)).process(f.image)
    assert r.status == "lost" and math.isnan(r.angle_deg)
    assert [r.seq for r in [trk.process(None), trk.process(None)]] == [3, 4]
    with pytest.raises(DataError):
        trk.process(np.zeros((10, 10, 3), np.float32))


def test_four_blobs_flagged_ambiguous():
    scene = ArmScene(orientation_deg=10, extra_targets=((1100.0, 120.0),))
    f = render_arm(scene, 100)
    r = ColorTracker(TrackerConfig(link_lengths_px=LINKS)).process(f.image)
    assert r.status == "ambiguous" and math.isnan(r.angle_deg)
    assert len(r.centroids) == 4 and r.labels.count("extra") == 1
    assert abs(r.angle_guess_deg - 100) < 0.5
    assert r.confidence <= 0.3
    # opting in: a far-away distractor is rejected by link-length consistency
    r2 = ColorTracker(TrackerConfig(link_lengths_px=LINKS, accept_extra_blobs=True)).process(f.image)
    assert r2.ok and abs(r2.angle_deg - 100) < 0.5
    _check_labels(r2, f)


def test_degraded_frames_stay_accurate():
    scene = ArmScene(orientation_deg=70, bend_sign=-1, noise_std=6.0, blur_sigma_px=1.5, gradient=0.3,
                     clutter=False)
    for a in (20, 90, 160):
        f = render_arm(scene, a, seed=a)
        r = ColorTracker(TrackerConfig(link_lengths_px=LINKS, bend_sign=-1)).process(f.image)
        assert r.ok, r.reason
        assert abs(r.angle_deg - a) < 1.0


def test_partial_occlusion_lowers_confidence():
    clean = render_arm(ArmScene(orientation_deg=20), 80)
    occl = render_arm(ArmScene(orientation_deg=20, occlusion=0.4), 80)
    cfg = TrackerConfig(link_lengths_px=LINKS, bend_sign=1)
    rc = ColorTracker(cfg).process(clean.image)
    ro = ColorTracker(cfg).process(occl.image)
    assert rc.ok and ro.status in ("ok", "ambiguous")
    assert ro.confidence < rc.confidence
    assert abs(ro.angle_guess_deg - 80) < 5.0


def test_kalman_smooths_noisy_ramp():
    rng = np.random.default_rng(1)
    kf = AngleKalman(accel_std_deg_s2=200.0, meas_std_deg=1.0)
    t = np.arange(300) / 30.0
    truth = 40 + 10 * t  # 40..140 deg
    meas = truth + rng.normal(0, 1.0, t.size)
    filt = np.array([kf.update(ti, zi) for ti, zi in zip(t, meas)])
    raw_rms = np.sqrt(np.mean((meas[30:] - truth[30:]) ** 2))
    f_rms = np.sqrt(np.mean((filt[30:] - truth[30:]) ** 2))
    assert f_rms < 0.6 * raw_rms
    assert math.isnan(kf.update(10.1, math.nan))


def test_tracker_kalman_output_marked():
    scene = ArmScene(shoulder_px=(500.0, 400.0))
    trk = ColorTracker(TrackerConfig(link_lengths_px=LINKS, kalman=True))
    for i, a in enumerate(np.linspace(100, 110, 10)):
        r = trk.process(render_arm(scene, a).image, t_source=i / 30)
        assert r.ok and abs(r.angle_deg - a) < 1.0 and abs(r.angle_raw_deg - a) < 0.5


def test_hsv_range_parse_and_wrap():
    r = HSVRange.parse("40,70,40:85,255,255")
    assert r.lower == (40, 70, 40) and str(r) == "40,70,40:85,255,255"
    for bad in ("1,2", "a,b,c:d,e,f", "40,70,40:200,255,255", "40,300,40:85,255,255"):
        with pytest.raises(ConfigError):
            HSVRange.parse(bad)
    red = HSVRange((170, 100, 100), (10, 255, 255))
    hsv = np.array([[[175, 200, 200], [5, 200, 200], [90, 200, 200]]], np.uint8)
    assert list(red.mask(hsv)[0]) == [255, 255, 0]


def test_labeler_config_errors():
    with pytest.raises(ConfigError):
        LinkLabeler(link_lengths_px=(220.0,))
    with pytest.raises(ConfigError):
        LinkLabeler(bend_sign=2)


def test_result_dict_and_points():
    f = render_arm(ArmScene(), 90)
    r = ColorTracker(TrackerConfig(link_lengths_px=LINKS)).process(f.image, timestamp=123.0, t_mono=4.0)
    d = r.to_dict()
    for k in ("seq", "timestamp", "t_mono", "angle_deg", "confidence", "status", "centroids", "labels"):
        assert k in d
    assert d["timestamp"] == 123.0 and d["status"] == "ok"
    assert sorted(d["labels"]) == ["elbow", "hand", "shoulder"]


def test_arm_points_geometry():
    scene = ArmScene(orientation_deg=90, shoulder_px=(100.0, 600.0))
    p = arm_points(scene, 90.0)
    assert p["elbow"] == pytest.approx([100.0, 380.0])  # straight up on screen
    assert p["hand"] == pytest.approx([300.0, 380.0])  # +90 deg CCW from elbow->shoulder (down) = right
    assert elbow_angles(p["shoulder"], p["elbow"], p["hand"]) == pytest.approx((90.0, 90.0))
