"""Sensor and disturbance models (pamtune.sensing.models)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pamtune.errors import ConfigError
from pamtune.sensing.models import (CameraModel, CapacitiveSensor, EncoderModel, FBGSensor, PlantVariation,
                                    PwmJitter, from_config)


def test_camera_latency_in_whole_frames_plus_processing():
    cam = CameraModel(fps=30.0, latency_frames=(1, 3), processing_s=0.013, noise_std=0.0, seed=0)
    lat = []
    for k in range(300):
        cam.capture(k / 30.0, float(k))
    # every pending sample: arrival - capture = k_lat / fps + processing (k_lat in 1..3)
    for arr, tc, _v in cam._pending:
        lat.append(arr - tc)
    frames = (np.array(lat) - 0.013) * 30.0
    np.testing.assert_allclose(frames, np.round(frames), atol=1e-9)
    assert set(np.round(frames).astype(int)) <= {1, 2, 3} and len(set(np.round(frames).astype(int))) == 3
    # arrivals keep capture order
    arr = np.array([p[0] for p in cam._pending])
    assert np.all(np.diff(arr) >= 0)


def test_camera_stream_read_is_newest_delivered_and_delayed():
    cam = CameraModel(fps=30.0, latency_frames=2, processing_s=0.0, noise_std=0.0, seed=0)
    assert cam.read(0.0) is None
    for k in range(10):
        cam.capture(k / 30.0, 10.0 * k)
    v, tc, arr = cam.read(5 / 30.0 + 1e-9)
    assert v == 30.0 and tc == pytest.approx(3 / 30.0) and arr == pytest.approx(5 / 30.0)


def test_camera_noise_and_dropped_frames():
    cam = CameraModel(fps=30.0, latency_frames=1, processing_s=0.0, noise_std=0.5, drop_prob=0.2, seed=1)
    t = np.arange(0, 100.0, 1 / 300.0)
    y = np.zeros_like(t)
    out = cam.apply(t, y)
    assert 0.15 < cam.dropped / cam.captured < 0.25
    assert 0.4 < np.std(out[t > 1.0]) < 0.6
    with pytest.raises(ConfigError) as e:
        CameraModel(drop_prob=1.0)
    assert e.value.field == "camera.drop_prob"
    with pytest.raises(ConfigError):
        CameraModel(latency_frames=(3, 1))


def test_camera_apply_step_delay():
    cam = CameraModel(fps=30.0, latency_frames=3, processing_s=0.013, noise_std=0.0, seed=0)
    t = np.arange(0, 1.0, 0.001)
    y = (t >= 0.5).astype(float)
    out = cam.apply(t, y)
    t_seen = t[np.argmax(out > 0.5)]
    # first frame at or after the step (0.5 exactly: frame 15), delivered 3 frames + 13 ms later
    assert t_seen == pytest.approx(0.5 + 3 / 30.0 + 0.013, abs=0.0011)


def test_capacitive_bandwidth_noise_resolution():
    s = CapacitiveSensor(bandwidth_hz=10.0, noise_std=0.0, resolution=0.0)
    dt = 1e-4
    v = [s.step(0.0, dt)] + [s.step(1.0, dt) for _ in range(int(1 / (2 * math.pi * 10.0) / dt))]
    assert v[-1] == pytest.approx(1 - math.exp(-1), abs=2e-3)  # one time constant: 63 %
    q = CapacitiveSensor(bandwidth_hz=0.0, noise_std=0.0, resolution=1e-6)
    assert q.step(12.4e-6, 0.01) == pytest.approx(12e-6) and q.step(12.6e-6, 0.01) == pytest.approx(13e-6)
    n = CapacitiveSensor(bandwidth_hz=0.0, noise_std=2e-6, resolution=0.0, seed=0)
    r = n.apply(np.arange(0, 1, 1e-3), np.zeros(1000))
    assert 1.7e-6 < r.std() < 2.3e-6


def test_fbg_sensitivities_and_resolution():
    f = FBGSensor()
    assert f.strain_sensitivity_pm_per_microstrain == pytest.approx(1.209, abs=0.002)  # ~1.2 pm/ue at 1550 nm
    assert f.temperature_sensitivity_pm_per_k == pytest.approx(10.0, abs=0.01)  # ~10 pm/degC
    assert float(f.shift_pm(100e-6)) == pytest.approx(120.9, abs=0.1)
    assert float(f.shift_pm(0.0, 2.0)) == pytest.approx(20.0, abs=0.02)
    # interrogator resolution 1 pm: readings are whole pm
    r = f.measure_pm(np.linspace(0, 10e-6, 50))
    np.testing.assert_allclose(r, np.round(r))
    # temperature cross-sensitivity: uncompensated, 1 K reads as ~8.3 ue; compensated, none
    eps = f.strain_from_shift(f.shift_pm(0.0, 1.0))
    assert float(eps) * 1e6 == pytest.approx(10.0 / 1.209, rel=0.01)
    assert float(f.strain_from_shift(f.shift_pm(50e-6, 1.0), 1.0)) == pytest.approx(50e-6)
    with pytest.raises(ConfigError):
        FBGSensor(p_e=1.2)


def test_encoder_quantisation():
    e = EncoderModel(500, 4)
    assert e.counts_per_rev == 2000 and e.resolution_deg == pytest.approx(0.18)
    a = np.linspace(-10, 10, 1001)
    m = e.measure_deg(a)
    assert np.all(a - m >= -1e-12) and np.all(a - m < 0.18 + 1e-12)
    assert len(np.unique(np.round(m / 0.18))) == len(np.unique(e.counts(a)))
    assert EncoderModel(500, 1).resolution_deg == pytest.approx(0.72)
    with pytest.raises(ConfigError):
        EncoderModel(500, 3)


def test_plant_variation_and_pwm_jitter():
    v = PlantVariation(supply_drift_std=0.02, supply_drift_max=0.05, friction_std=0.1, reset_std=0.2, seed=3)
    d = [v.sample() for _ in range(500)]
    sup = np.array([x["supply_factor"] for x in d])
    assert np.all(np.abs(sup - 1) <= 0.05 + 1e-12) and np.ptp(sup) > 0.02  # a bounded random walk
    assert np.all(np.abs(np.diff(sup)) < 0.1)
    fr = np.array([x["friction_factor"] for x in d])
    assert 0.07 < fr.std() < 0.13 and np.all(fr >= 0)
    off = np.array([x["start_offset"] for x in d])
    assert 0.15 < off.std() < 0.25
    j = PwmJitter(0.002, seed=0)
    dl = np.array([j.delay_s() for _ in range(1000)])
    assert dl.min() >= 0 and dl.max() <= 0.002 and dl.mean() == pytest.approx(0.001, abs=1e-4)
    assert PwmJitter(0.0).delay_s() == 0.0


def test_from_config_defaults_and_errors():
    m = from_config({}, "arm", seed=0)
    assert m.sensor == "camera" and m.camera is not None and m.capacitive is None
    assert m.variation.reset_std == 0.2  # degrees for the arm
    m = from_config({}, "mass_spring", seed=0)
    assert m.sensor == "capacitive" and m.variation.reset_std == pytest.approx(2e-4)  # metres for the mass
    m = from_config({"sensor": "encoder", "encoder": {"lines": 1000}, "variation": False, "pwm_jitter_s": 0}, "arm")
    assert m.encoder.lines == 1000 and m.variation is None and m.jitter is None
    for bad, field in (({"sensor": "sonar"}, "bench.virtual.sensor"), ({"lidar": {}}, "bench.virtual.lidar"),
                       ({"camera": {"fsp": 30}}, "bench.virtual")):
        with pytest.raises(ConfigError) as e:
            from_config(bad, "arm")
        assert e.value.field == field
    a = from_config({"seed": 5}, "arm").camera.apply(np.arange(0, 1, 0.01), np.zeros(100))
    b = from_config({"seed": 5}, "arm").camera.apply(np.arange(0, 1, 0.01), np.zeros(100))
    np.testing.assert_array_equal(a, b)  # seeded: reproducible
