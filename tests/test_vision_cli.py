"""``pamtune track`` run as a real subprocess."""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np

from pamtune.sensing.stream import AngleStreamReceiver
from pamtune.sensing.vision.synthetic import ArmScene, render_arm, write_frames

ANGLES = list(np.linspace(160, 15, 16))


def _run(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "pamtune", "track", *args], capture_output=True, text=True,
                          timeout=timeout)


def _frames(tmp_path, extra_blank=True):
    scene = ArmScene(shoulder_px=(520.4, 430.6))
    imgs = [render_arm(scene, a).image for a in ANGLES]
    if extra_blank:
        imgs.append(np.full_like(imgs[0], 140))  # targets lost
    d = tmp_path / "frames"
    write_frames(d, imgs)
    return d


def test_track_folder_csv_json(tmp_path):
    d = _frames(tmp_path)
    out = tmp_path / "out.csv"
    with AngleStreamReceiver("127.0.0.1", 0) as rx:
        p = _run("--source", str(d), "--csv", str(out), "--json", "--links", "220,200",
                 "--stream", f"udp://127.0.0.1:{rx.port}")
        assert p.returncode == 0, p.stderr
        summary = json.loads(p.stdout)
        latest = rx.latest(wait_s=1.0)
    assert summary["frames"] == len(ANGLES) + 1
    assert summary["status_counts"]["ok"] == len(ANGLES) and summary["status_counts"]["lost"] == 1
    assert summary["last"]["status"] == "lost" and summary["last"]["angle_deg"] is None
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == len(ANGLES) + 1
    for row, a in zip(rows, ANGLES):
        assert row["status"] == "ok" and abs(float(row["angle_deg"]) - a) < 0.5
    assert rows[-1]["status"] == "lost" and rows[-1]["angle_deg"] == ""
    assert [int(r["seq"]) for r in rows] == list(range(len(rows)))
    # the stream's latest sample is the last frame, flagged lost
    assert latest is not None and latest.seq == len(ANGLES) and latest.status == "lost" and math.isnan(latest.angle_deg)
    assert rx.received >= 1


def test_track_text_mode_reports_lost(tmp_path):
    d = _frames(tmp_path)
    p = _run("--source", str(d), "--links", "220,200", "--max-frames", "20")
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert len(lines) == len(ANGLES) + 1
    assert lines[-1].split()[2:] == ["nan", "0.000", "lost"]
    assert "targets LOST" in p.stderr


def test_track_max_frames_and_errors(tmp_path):
    d = _frames(tmp_path, extra_blank=False)
    p = _run("--source", str(d), "--json", "--max-frames", "3", "--links", "220,200")
    assert p.returncode == 0 and json.loads(p.stdout)["frames"] == 3
    p = _run("--source", "99")
    assert p.returncode == 2 and "camera 99 could not be opened" in p.stderr and "Traceback" not in p.stderr



def _main(capsys, *args):
    """``pamtune track`` in this process (the same entry point as the console script)."""
    from pamtune.cli import main

    try:
        rc = main(["track", *args])
    except SystemExit as exc:  # argparse errors
        rc = exc.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_track_bad_arguments_are_one_line_errors(tmp_path, capsys):
    d = _frames(tmp_path, extra_blank=False)
    rc, out, err = _main(capsys, "--source", str(tmp_path / "nope.mp4"))
    assert rc == 2 and "no such file or folder" in err and err.count("\n") == 1
    rc, out, err = _main(capsys, "--source", str(d), "--hsv", "40,70")
    assert rc == 2 and "--hsv" in err
    rc, out, err = _main(capsys, "--source", str(d), "--stream", "tcp://x:1", "--json")
    assert rc == 2 and json.loads(out)["type"] == "ConfigError"


def test_track_show_without_display(tmp_path):
    d = _frames(tmp_path, extra_blank=False)
    p = subprocess.run([sys.executable, "-m", "pamtune", "track", "--source", str(d), "--show", "--quiet",
                        "--max-frames", "2", "--hsv", "auto"], capture_output=True, text=True, timeout=120,
                       env={"PATH": "/usr/bin:/bin", "HOME": "/tmp"})
    assert p.returncode == 0, p.stderr
    assert "--show ignored" in p.stderr and "calibrated target colour" in p.stderr
