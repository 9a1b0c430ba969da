"""ArUco-marker tracker on synthetic frames."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pamtune.errors import ConfigError
from pamtune.sensing.vision import TrackerConfig
from pamtune.sensing.vision.aruco import ArucoTracker, quad_centre
from pamtune.sensing.vision.synthetic import ArmScene, render_aruco_arm

LINKS = (220.0, 200.0)


@pytest.mark.parametrize("orientation", [0, 35, 160, 270])
@pytest.mark.parametrize("downscale", [1, 2])
def test_aruco_angles(orientation, downscale):
    trk = ArucoTracker(TrackerConfig(link_lengths_px=LINKS), downscale=downscale)
    for a in (30, 75, 120, 180):
        f = render_aruco_arm(ArmScene(orientation_deg=orientation), a)
        r = trk.process(f.image)
        assert r.ok, r.reason
        assert abs(r.angle_deg - f.angle_deg) < 0.5
        for k, p in f.points.items():
            assert math.hypot(r.points[k][0] - p[0], r.points[k][1] - p[1]) < 1.0


def test_aruco_missing_and_duplicate_markers():
    trk = ArucoTracker(TrackerConfig(link_lengths_px=LINKS))
    f = render_aruco_arm(ArmScene(), 90, ids=(0, 1, 7))
    r = trk.process(f.image)
    assert r.status == "lost" and math.isnan(r.angle_deg) and "id 2 not found" in r.reason
    f = render_aruco_arm(ArmScene(), 90, ids=(0, 1, 1))
    r = trk.process(f.image)
    assert r.status == "ambiguous" and math.isnan(r.angle_deg)
    r = trk.process(np.full((720, 1280, 3), 200, np.uint8))
    assert r.status == "lost"


def test_aruco_config_errors():
    with pytest.raises(ConfigError):
        ArucoTracker(dictionary="DICT_NOPE")
    with pytest.raises(ConfigError):
        ArucoTracker(ids=(1, 1, 2))


def test_quad_centre_perspective():
    c = np.array([[0, 0], [10, 0], [8, 6], [2, 6]], float)
    # diagonals (0,0)-(8,6) and (10,0)-(2,6) intersect at x=5
    assert quad_centre(c)[0] == pytest.approx(5.0)
    assert quad_centre(c)[1] == pytest.approx(3.75)
