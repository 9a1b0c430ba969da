"""Static force models against hand-computed values, limits and published figures."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

import pamtune.models.force_models as fm
from pamtune.errors import ConfigError
from pamtune.models.force_models import available_models, get_model


def test_registry_lists_the_models():
    names = available_models()
    for n in ("gaylord", "tondu-lopez", "klute-hannaford", "elastic"):
        assert n in names
        m = get_model(n)
        assert m.name == n
        assert m.param_names() == [p.name for p in type(m).PARAMS]
    with pytest.raises(ConfigError, match="--model"):
        get_model("nope")


def test_gaylord_table1_hand_value():
    # dV/dl = (L^2 - 3 l^2) / (4 pi n^2) at l0 = 0.127, L = 0.145, n = 1.6, by hand:
    # (0.021025 - 0.048387) / 32.1699 = -8.5054e-4 m^2  ->  85.05 N per bar.
    dvdl = (0.145 ** 2 - 3 * 0.127 ** 2) / (4 * math.pi * 1.6 ** 2)
    assert dvdl == pytest.approx(-8.505e-4, rel=1e-3)
    g = get_model("gaylord", thread_length_m=0.145, turns=1.6, rest_length_m=0.127)
    assert g.force(1e5, 0.127) == pytest.approx(85.05, abs=0.05)
    assert g.force(2e5, 0.127) == pytest.approx(2 * 85.05, abs=0.1)
    # zero force at L / sqrt(3) = 83.72 mm, slack (clamped) below it, raw negative below it
    assert g.force(5e5, 0.145 / math.sqrt(3)) == pytest.approx(0.0, abs=1e-9)
    assert g.force(5e5, 0.07) == 0.0
    assert g.force(5e5, 0.07, clamp=False) < 0


def test_gaylord_uses_the_simulators_pressure_tension(monkeypatch):
    g = get_model("gaylord")
    monkeypatch.setattr(fm, "pressure_tension", lambda dP, l, L, n: np.full(np.shape(l), 123.0))
    assert g.force(1e5, 0.12) == pytest.approx(123.0)


def test_vectorised_broadcasting():
    for name in available_models():
        m = get_model(name)
        p = np.linspace(0, 6e5, 4)[:, None]
        l = np.linspace(0.09, 0.127, 5)[None, :]
        out = m.force(p, l)
        assert out.shape == (4, 5)
        assert np.all(out >= 0)
        for i in range(4):
            for j in range(5):
                assert out[i, j] == pytest.approx(float(m.force(float(p[i, 0]), float(l[0, j]))))


def test_tondu_lopez_with_k1_is_the_ideal_cylinder():
    g = get_model("gaylord", thread_length_m=0.145, turns=1.6, rest_length_m=0.127)
    theta0 = math.acos(0.127 / 0.145)
    r0 = 0.5 * math.sqrt(0.145 ** 2 - 0.127 ** 2) / (math.pi * 1.6)
    t = get_model("tondu-lopez", rest_radius_m=r0, rest_braid_angle_deg=math.degrees(theta0),
                  rest_length_m=0.127, k0=1.0, k_a=0.0)
    p = np.array([1e5, 3e5, 6e5])
    l = np.array([0.127, 0.11, 0.095])
    np.testing.assert_allclose(t.force(p, l), g.force(p, l), rtol=1e-9)
    frag = t.muscle_fragment()
    assert frag["thread_length_m"] == pytest.approx(0.145) and frag["turns"] == pytest.approx(1.6)
    # the correction factor shortens the contraction range: k > 1 -> zero force at smaller eps
    tk = t.with_params(k0=1.3)
    eps_max_ideal = (1 - math.sqrt((1 / math.sin(theta0) ** 2) / (3 / math.tan(theta0) ** 2)))
    l_zero = 0.127 * (1 - eps_max_ideal / 1.3)
    assert tk.force(4e5, l_zero, clamp=False) == pytest.approx(0.0, abs=1e-6)
    assert t.force(4e5, l_zero) > 0


def _mr_energy(l, l0, L, n, t0, c10, c01):
    """Independent bladder energy: integrate W over the wall with scipy.quad."""
    Ro = 0.5 * math.sqrt(L * L - l0 * l0) / (math.pi * n)
    Ri = Ro - t0
    ro2 = (L * L - l * l) / (4 * math.pi ** 2 * n ** 2)
    lam1 = l / l0

    def w(R):
        r = math.sqrt(ro2 - (Ro * Ro - R * R) * l0 / l)
        lam2 = r / R
        lam3 = 1 / (lam1 * lam2)
        I1 = lam1 ** 2 + lam2 ** 2 + lam3 ** 2
        I2 = lam1 ** -2 + lam2 ** -2 + lam3 ** -2
        return (c10 * (I1 - 3) + c01 * (I2 - 3)) * 2 * math.pi * R * l0

    return quad(w, Ri, Ro, epsabs=1e-14, epsrel=1e-12)[0]


def test_klute_hannaford_energy_derivative_matches_numerical_derivative():
    kw = dict(thread_length_m=0.145, turns=1.6, rest_length_m=0.127, wall_thickness_m=1.2e-3,
              c10_pa=2e5, c01_pa=5e4)
    kh = get_model("klute-hannaford", **kw)
    args = (0.127, 0.145, 1.6, 1.2e-3, 2e5, 5e4)
    for l in (0.10, 0.115, 0.127, 0.13):
        h = 1e-6
        num = (_mr_energy(l + h, *args) - _mr_energy(l - h, *args)) / (2 * h)
        assert float(kh.elastic_tension(l)) == pytest.approx(num, rel=1e-4, abs=1e-6)
    assert float(kh.elastic_tension(0.127)) == pytest.approx(0.0, abs=1e-9)
    assert float(kh.elastic_tension(0.11)) < 0 < float(kh.elastic_tension(0.13))
    # the bladder lowers the force; without it the model is the ideal cylinder
    g = get_model("gaylord", thread_length_m=0.145, turns=1.6, rest_length_m=0.127)
    assert kh.force(3e5, 0.11) < g.force(3e5, 0.11)
    soft = kh.with_params(c10_pa=0.0, c01_pa=0.0)
    assert soft.force(3e5, 0.11) == pytest.approx(float(g.force(3e5, 0.11)))


def test_elastic_reduces_to_gaylord_and_has_a_pressure_threshold():
    g = get_model("gaylord", thread_length_m=0.145, turns=1.6, rest_length_m=0.127)
    e0 = get_model("elastic", thread_length_m=0.145, turns=1.6, rest_length_m=0.127)
    np.testing.assert_allclose(e0.force([1e5, 5e5], [0.12, 0.1]), g.force([1e5, 5e5], [0.12, 0.1]))
    e = e0.with_params(bladder_force_n=20.0, bladder_length_m=0.003)
    # at 0.11 m the ideal area is -dV/dl; threshold pressure = F_s tanh(dl/delta) / area
    area = -(0.145 ** 2 - 3 * 0.11 ** 2) / (4 * math.pi * 1.6 ** 2)
    p_th = 20.0 * math.tanh(0.017 / 0.003) / area
    assert e.force(0.99 * p_th, 0.11) == 0.0
    assert e.force(1.01 * p_th, 0.11) > 0.0


def test_parameter_validation_and_with_params():
    g = get_model("gaylord")
    g2 = g.with_params(turns=2.0)
    assert g["turns"] == 1.6 and g2["turns"] == 2.0
    with pytest.raises(ConfigError, match="turns"):
        g.with_params(turns=-1.0)
    with pytest.raises(ConfigError, match="one of"):
        get_model("gaylord", colour=1.0)
    with pytest.raises(ConfigError, match="rest_length_m"):
        get_model("gaylord", thread_length_m=0.1, rest_length_m=0.2)
    with pytest.raises(ConfigError):
        get_model("elastic", beta_per_pa=float("nan"))
