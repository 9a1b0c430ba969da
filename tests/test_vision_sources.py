"""Frame sources, the synthetic renderer and a video round trip."""
from __future__ import annotations

import numpy as np
import pytest

from pamtune.errors import ConfigError, DataError
from pamtune.sensing.vision import ColorTracker, TrackerConfig
from pamtune.sensing.vision.sources import (
    CameraSource, FolderSource, IterableSource, VideoFileSource, open_source,
)
from pamtune.sensing.vision.synthetic import (
    ArmScene, read_video, render_arm, sweep, write_frames, write_video,
)

LINKS = (220.0, 200.0)


def test_supersampled_centroid_is_exact():
    """The coverage-weighted centroid of a rendered disc is the requested point (no ss shift)."""
    for ss in (1, 3, 4):
        scene = ArmScene(supersample=ss, target_bgr=(0, 255, 0), background_bgr=(0, 0, 0),
                         link_bgr=(0, 0, 0), shoulder_px=(300.3, 200.7))
        f = render_arm(scene, 90)
        g = f.image[:, :, 1].astype(float)
        for k in ("shoulder", "elbow", "hand"):
            x, y = f.points[k]
            x0, y0 = int(x) - 20, int(y) - 20
            w = g[y0:y0 + 41, x0:x0 + 41]
            yy, xx = np.mgrid[y0:y0 + 41, x0:x0 + 41]
            cx, cy = (w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()
            tol = 0.02 if ss > 1 else 0.1
            assert abs(cx - x) < tol and abs(cy - y) < tol, (ss, k, cx - x, cy - y)


@pytest.mark.parametrize("fourcc,ext", [("MJPG", ".avi"), ("mp4v", ".mp4")])
def test_video_round_trip(tmp_path, fourcc, ext):
    scene = ArmScene(shoulder_px=(450.0, 420.0))
    angles = np.linspace(150, 30, 12)
    frames = [f.image for f in sweep(scene, angles)]
    path = write_video(tmp_path / f"arm{ext}", frames, fps=30, fourcc=fourcc)
    back = read_video(path)
    assert len(back) == len(frames) and back[0].shape == frames[0].shape
    trk = ColorTracker(TrackerConfig(link_lengths_px=LINKS))
    with open_source(path) as src:
        assert isinstance(src, VideoFileSource)
        got = [trk.process(fr.image, fr.t_wall, fr.t_mono, fr.t_source) for fr in src]
    assert len(got) == len(angles)
    for r, a in zip(got, angles):
        assert r.ok and abs(r.angle_deg - a) < 1.0  # lossy codec


def test_folder_source_sorted_and_bad_file(tmp_path):
    frames = [render_arm(ArmScene(), a).image for a in (40, 80)]
    write_frames(tmp_path, frames)
    (tmp_path / "frame_000001b.png").write_bytes(b"not a png")
    (tmp_path / "notes.txt").write_text("ignored")
    src = open_source(str(tmp_path))
    assert isinstance(src, FolderSource)
    got = list(src)
    assert [f.name for f in got] == ["frame_000000.png", "frame_000001.png", "frame_000001b.png"]
    assert got[2].image is None
    assert got[1].t_source == pytest.approx(1 / 30)
    r = ColorTracker().process(got[2].image)
    assert r.status == "no_frame"


def test_source_errors(tmp_path):
    with pytest.raises(ConfigError, match="camera 99 could not be opened"):
        open_source(99)
    with pytest.raises(ConfigError, match="camera 98"):
        open_source("98")
    with pytest.raises(ConfigError, match="no such file or folder"):
        open_source(str(tmp_path / "missing.mp4"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no image files"):
        open_source(tmp_path / "empty")
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"\x00" * 100)
    with pytest.raises(ConfigError):
        VideoFileSource(bad)
    with pytest.raises(ConfigError):
        CameraSource(97)


def test_iterable_source():
    imgs = [render_arm(ArmScene(), 60).image, None]
    src = open_source(iter(imgs))
    assert isinstance(src, IterableSource)
    out = list(src)
    assert out[0].image is imgs[0] and out[1].image is None and out[1].index == 1


def test_degradations_change_the_image():
    base = render_arm(ArmScene(), 90).image
    for kw in ({"noise_std": 5.0}, {"blur_sigma_px": 2.0}, {"gradient": 0.3}, {"occlusion": 0.5}, {"clutter": True}):
        img = render_arm(ArmScene(**kw), 90, seed=0).image
        assert img.shape == base.shape and np.abs(img.astype(int) - base).max() > 10, kw
    assert render_arm(ArmScene(width=640, height=480, upper_len_px=110, fore_len_px=100), 90).image.shape == (480, 640, 3)
