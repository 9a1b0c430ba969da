"""Colour calibration from a sample frame."""
from __future__ import annotations

import numpy as np
import pytest

from pamtune.errors import ConfigError, DataError
from pamtune.sensing.vision import ColorTracker, TrackerConfig
from pamtune.sensing.vision.calibrate import calibrate, calibrate_hsv
from pamtune.sensing.vision.synthetic import ArmScene, render_arm

LINKS = (220.0, 200.0)


@pytest.mark.parametrize("bgr", [(60, 200, 50), (210, 80, 30), (40, 40, 210), (30, 190, 230)])
def test_calibrated_range_tracks(bgr):
    scene = ArmScene(target_bgr=bgr, noise_std=3.0, gradient=0.2, orientation_deg=25)
    f = render_arm(scene, 70, seed=2)
    cal = calibrate(f.image)
    assert cal.n_blobs == 3
    r = ColorTracker(TrackerConfig(hsv=cal.hsv, link_lengths_px=LINKS)).process(f.image)
    assert r.ok and abs(r.angle_deg - 70) < 0.5
    # a different colour's range must not see these targets
    other = ColorTracker(TrackerConfig(link_lengths_px=LINKS)).process(f.image)
    if bgr != (60, 200, 50):
        assert other.status == "lost"


def test_calibrate_prefers_disc_cluster_over_clutter():
    # green targets with red/blue/yellow clutter: the green cluster is the one with 3 discs
    f = render_arm(ArmScene(clutter=True), 100)
    cal = calibrate(f.image)
    assert 50 <= cal.hue_peak <= 75
    r = ColorTracker(TrackerConfig(hsv=cal.hsv, link_lengths_px=LINKS)).process(f.image)
    assert r.ok and abs(r.angle_deg - 100) < 0.5


def test_calibrate_click_and_roi():
    f = render_arm(ArmScene(target_bgr=(210, 80, 30), clutter=False), 80)
    x, y = f.points["elbow"]
    h1 = calibrate_hsv(f.image, click=(x, y))
    h2 = calibrate_hsv(f.image, roi=(int(x) - 10, int(y) - 10, 20, 20))
    for h in (h1, h2):
        r = ColorTracker(TrackerConfig(hsv=h, link_lengths_px=LINKS)).process(f.image)
        assert r.ok and abs(r.angle_deg - 80) < 0.5


def test_calibrate_errors():
    with pytest.raises(DataError):
        calibrate(np.full((100, 100, 3), 128, np.uint8))
    img = render_arm(ArmScene(), 90).image
    with pytest.raises(ConfigError):
        calibrate(img, click=(5000, 5))
    with pytest.raises(ConfigError):
        calibrate(img, roi=(0, 0, 0, 5))
