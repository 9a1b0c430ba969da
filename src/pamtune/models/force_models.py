"""Static force models of McKibben muscles behind one interface (thesis section 3.2).

Every model maps gauge pressure ``p`` [Pa] and muscle length ``l`` [m] to the muscle's
**tension** [N] (tension positive: a muscle that pulls has ``T > 0``), vectorised over NumPy
arrays with broadcasting. Models carry named parameters with units, bounds and defaults so that
:mod:`pamtune.ident.static_fit` can fit them and :mod:`pamtune.design` can size them.

Models
------
``gaylord``
    Ideal cylinder, Gaylord (1958) / Chou & Hannaford (1996), thesis eq. 3.10. Calls
    :func:`pamtune.models.muscle.pressure_tension`, the same function the simulator uses.
``tondu-lopez``
    Tondu & Lopez (2000): ``T = pi r0^2 p [a (1 - k eps)^2 - b]`` with ``a = 3/tan^2 a0``,
    ``b = 1/sin^2 a0``, contraction ratio ``eps = (l0 - l)/l0`` and an end-effect correction
    factor that depends on pressure, ``k(p) = k0 + k_a exp(-p / k_p)`` (a constant ``k`` is the
    special case ``k_a = 0``).
``klute-hannaford``
    Klute & Hannaford (2000): the ideal cylinder minus the elastic energy of a thick-walled,
    incompressible Mooney-Rivlin bladder, ``T = -p dV/dl + dE/dl`` with
    ``E = int W dV_ref``, ``W = C10 (I1 - 3) + C01 (I2 - 3)``, integrated over the wall by
    Gauss-Legendre quadrature. The bladder is stress-free at the rest length ``l0``.
``elastic``
    pamtune's own *physically motivated* model in the spirit of Martens & Boblan (2017) (it is
    **not** their published equation, which we could not check): the ideal cylinder with a
    pressure-dependent effective area, minus a bladder/end-cap resistance that grows with
    contraction and saturates, as the inflation pressure of a rubber tube does::

        T = pressure_tension(p, l, L, n) * (1 - beta p)
            - F_s tanh((l0 - l) / delta) - k_s (l0 - l)

    ``beta`` [1/Pa] is the pressure correction (braid/bladder stretch, end effects), ``F_s`` [N]
    the saturating bladder resistance, ``delta`` [m] the contraction over which it builds up and
    ``k_s`` [N/m] a residual linear stiffness (length-dependent stiffness
    ``dF/dl = F_s / delta sech^2(...) + k_s``).

All models clamp the tension at zero by default (a braided sleeve cannot push);
``force(..., clamp=False)`` returns the raw model value.

Each model's equation is one ``@physics`` function (:func:`tondu_lopez_tension`,
:func:`klute_hannaford_tension`, :func:`elastic_model_tension`; Gaylord is
:func:`pamtune.models.muscle.pressure_tension`): the model classes call it on NumPy arrays and the
compiled simulator (``prescribed-pressure``'s ``muscle.force_model``) compiles the same function.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, Iterable, Mapping

import numpy as np

from ..errors import ConfigError
from ._jit import physics
from .geometry import PI, diameter, zero_force_length
from .muscle import pressure_tension

__all__ = [
    "Param", "StaticForceModel", "GaylordModel", "TonduLopezModel", "KluteHannafordModel",
    "ElasticModel", "get_model", "available_models", "register_model",
    "tondu_lopez_tension", "klute_hannaford_tension", "elastic_model_tension",
    "mooney_rivlin_tube_energy_derivative",
]


# --------------------------------------------------------------------------------------------- equations
# One definition of each model's tension (unclamped) [N]; scalars in compiled kernels, broadcasting
# NumPy arrays in Python.

@physics
def tondu_lopez_tension(p, l, l0, r0, alpha0_deg, k0, k_a, k_p):
    """Tondu-Lopez tension [N], unclamped: ``pi r0^2 p [a (1 - k(p) eps)^2 - b]`` with
    ``a = 3/tan^2 alpha0``, ``b = 1/sin^2 alpha0``, ``eps = (l0 - l)/l0``,
    ``k(p) = k0 + k_a exp(-p / k_p)``.

    Parameters
    ----------
    p : float or ndarray
        Gauge pressure [Pa].
    l : float or ndarray
        Muscle length [m].
    l0, r0 : float or ndarray
        Rest length [m], rest radius [m].
    alpha0_deg : float or ndarray
        Rest braid angle [deg].
    k0, k_a : float or ndarray
        End-effect correction at high pressure, extra correction at low pressure [-].
    k_p : float or ndarray
        Pressure scale of the correction's decay [Pa].
    """
    a0 = alpha0_deg * (np.pi / 180.0)
    ta = np.tan(a0)
    sa = np.sin(a0)
    a = 3.0 / (ta * ta)
    b = 1.0 / (sa * sa)
    k = k0 + k_a * np.exp(-p / k_p)
    w = 1.0 - k * ((l0 - l) / l0)
    return np.pi * r0 * r0 * p * (a * w * w - b)


@physics
def elastic_model_tension(p, l, L, n, l0, beta, fs, delta, ks):
    """pamtune's elastic model's tension [N], unclamped:
    ``pressure_tension(p, l, L, n) (1 - beta p) - F_s tanh((l0 - l)/delta) - k_s (l0 - l)``.

    Parameters
    ----------
    p, l : float or ndarray
        Gauge pressure [Pa], muscle length [m].
    L, n, l0 : float or ndarray
        Thread length [m], turns [-], rest length [m].
    beta : float or ndarray
        Pressure correction of the effective area [1/Pa].
    fs, delta, ks : float or ndarray
        Saturating bladder resistance [N], the contraction over which it builds up [m], residual
        linear stiffness [N/m].
    """
    dl = l0 - l
    return pressure_tension(p, l, L, n) * (1.0 - beta * p) - fs * np.tanh(dl / delta) - ks * dl


# Gauss-Legendre nodes on [0, 1] for the integral over the bladder wall (compile-time constants in
# the kernels).
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W


@physics
def mooney_rivlin_dedl(l, l0, L, n, t0, c10, c01):
    """dE/dl [N] of the Mooney-Rivlin bladder (:func:`mooney_rivlin_tube_energy_derivative`),
    for scalars (compiled) or broadcasting arrays (NumPy; the shape of the broadcast inputs)."""
    Ro = 0.5 * diameter(l0, L, n)
    Ri = np.maximum(Ro - t0, 1e-9)
    ro2 = (L * L - l * l) / (4.0 * PI * PI * n * n)
    dro2 = -l / (2.0 * PI * PI * n * n)
    lam1 = l / l0
    out = 0.0 * l
    for j in range(6):
        R = Ri + _GL_X[j] * (Ro - Ri)
        r2 = np.maximum(ro2 - (Ro * Ro - R * R) * l0 / l, 1e-18)
        dr2 = dro2 + (Ro * Ro - R * R) * l0 / (l * l)
        lam2 = np.sqrt(r2) / R
        dlam2 = dr2 / (2.0 * np.sqrt(r2) * R)
        i1_1 = 2 * lam1 - 2 / (lam1 ** 3 * lam2 ** 2)
        i1_2 = 2 * lam2 - 2 / (lam1 ** 2 * lam2 ** 3)
        i2_1 = -2 / lam1 ** 3 + 2 * lam1 * lam2 ** 2
        i2_2 = -2 / lam2 ** 3 + 2 * lam1 ** 2 * lam2
        dW = (c10 * i1_1 + c01 * i2_1) / l0 + (c10 * i1_2 + c01 * i2_2) * dlam2
        out = out + _GL_W[j] * (Ro - Ri) * dW * 2.0 * PI * R * l0
    return out


@physics
def klute_hannaford_tension(p, l, L, n, l0, t0, c10, c01):
    """Klute-Hannaford tension [N], unclamped: the ideal cylinder
    (:func:`pamtune.models.muscle.pressure_tension`) plus the Mooney-Rivlin bladder's ``dE/dl``
    (:func:`mooney_rivlin_dedl`; stress free at ``l0``, wall ``t0`` [m], constants ``c10``,
    ``c01`` [Pa])."""
    return pressure_tension(p, l, L, n) + mooney_rivlin_dedl(l, l0, L, n, t0, c10, c01)


@dataclass(frozen=True)
class Param:
    """One named model parameter.

    Attributes
    ----------
    name : str
        Field name, unit in the name where it has one (``thread_length_m``).
    unit : str
        SI unit (``"m"``, ``"Pa"``, ``"-"``...).
    default : float
        Default value (thesis Table 1 geometry where it applies).
    lower, upper : float
        Physical bounds used by fitting and validation.
    doc : str
        One-line description.
    fit : bool
        Whether :func:`pamtune.ident.static_fit.fit_static` fits it by default (``False`` for
        parameters that the data cannot separate from others; they stay at their value unless
        freed).
    """

    name: str
    unit: str
    default: float
    lower: float
    upper: float
    doc: str
    fit: bool = True


class StaticForceModel(ABC):
    """Base class of static force models ``T(p_gauge, l)`` [N], tension positive.

    Parameters
    ----------
    **params : float
        Values of the parameters in :attr:`PARAMS`; missing ones take their default.

    Raises
    ------
    ConfigError
        For an unknown parameter name, a non-finite value or one outside its bounds.
    """

    #: Registry name of the model.
    name: ClassVar[str] = ""
    #: One-line description.
    summary: ClassVar[str] = ""
    #: The parameters, in fit-vector order.
    PARAMS: ClassVar[tuple[Param, ...]] = ()

    def __init__(self, **params: float):
        known = {p.name: p for p in self.PARAMS}
        for k in params:
            if k not in known:
                raise ConfigError(f"{self.name}.{k}", params[k], f"one of {', '.join(known)}")
        values: dict[str, float] = {}
        for p in self.PARAMS:
            v = params.get(p.name, p.default)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise ConfigError(f"{self.name}.{p.name}", v, f"a number [{p.unit}]") from None
            if not math.isfinite(v) or v < p.lower or v > p.upper:
                raise ConfigError(f"{self.name}.{p.name}", v,
                                  f"a number in [{p.lower:g}, {p.upper:g}] {p.unit}")
            values[p.name] = v
        self._values = values
        self._check()

    # -- parameters -------------------------------------------------------------------------
    def _check(self) -> None:
        """Hook for cross-parameter validation (raise ConfigError)."""

    @classmethod
    def param_names(cls) -> list[str]:
        """Names of the parameters, in fit-vector order."""
        return [p.name for p in cls.PARAMS]

    @classmethod
    def param_spec(cls, name: str) -> Param:
        """The :class:`Param` called ``name``."""
        for p in cls.PARAMS:
            if p.name == name:
                return p
        raise ConfigError(f"{cls.name} parameter", name, ", ".join(cls.param_names()))

    @property
    def params(self) -> dict[str, float]:
        """Current parameter values (a copy)."""
        return dict(self._values)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def with_params(self, **changes: float) -> "StaticForceModel":
        """A new model of the same kind with some parameters changed."""
        return type(self)(**{**self._values, **changes})

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v:.6g}" for k, v in self._values.items())
        return f"{type(self).__name__}({inner})"

    def to_dict(self) -> dict[str, Any]:
        """``{"model": name, "params": {...}}`` (JSON/TOML friendly)."""
        return {"model": self.name, "params": self.params}

    # -- physics ----------------------------------------------------------------------------
    @abstractmethod
    def raw_force(self, p_gauge: np.ndarray, l: np.ndarray) -> np.ndarray:
        """Unclamped model tension [N] (may be negative where the model would push)."""

    def force(self, p_gauge: Any, l: Any, clamp: bool = True) -> np.ndarray:
        """Muscle tension [N], tension positive.

        Parameters
        ----------
        p_gauge : float or array_like
            Gauge pressure [Pa] (``P_int - P_ext``).
        l : float or array_like
            Muscle length [m]; broadcast against ``p_gauge``.
        clamp : bool
            Clamp at zero (default): a braided muscle cannot push, it goes slack.

        Returns
        -------
        ndarray
            Tension [N] with the broadcast shape of the inputs.
        """
        p = np.asarray(p_gauge, dtype=float)
        ll = np.asarray(l, dtype=float)
        t = self.raw_force(p, ll)
        return np.maximum(t, 0.0) if clamp else t

    def rest_length(self) -> float | None:
        """Rest length [m] the model refers contraction to, if it has one."""
        return self._values.get("rest_length_m")

    def muscle_fragment(self) -> dict[str, float] | None:
        """Geometry for the simulator's ``[muscle]`` table, for models with a braid geometry."""
        v = self._values
        if "thread_length_m" in v and "turns" in v:
            out = {"thread_length_m": v["thread_length_m"], "turns": v["turns"]}
            if "rest_length_m" in v:
                out = {"rest_length_m": v["rest_length_m"], **out}
            return out
        return None


# ---------------------------------------------------------------------------------------------
_REGISTRY: dict[str, type[StaticForceModel]] = {}


def register_model(cls: type[StaticForceModel]) -> type[StaticForceModel]:
    """Class decorator: add a model to the registry under ``cls.name``."""
    _REGISTRY[cls.name] = cls
    return cls


def available_models() -> list[str]:
    """Names of the registered static force models."""
    return list(_REGISTRY)


def get_model(name: str, **params: float) -> StaticForceModel:
    """Instantiate the registered model ``name`` with ``params`` (defaults for the rest)."""
    try:
        cls = _REGISTRY[name]
    except KeyError:
        raise ConfigError("--model", name, f"one of {', '.join(_REGISTRY)}") from None
    return cls(**params)


def model_class(name: str) -> type[StaticForceModel]:
    """The registered class of model ``name``."""
    if name not in _REGISTRY:
        raise ConfigError("--model", name, f"one of {', '.join(_REGISTRY)}")
    return _REGISTRY[name]


# ---------------------------------------------------------------------------------------------
_L = Param("thread_length_m", "m", 0.145, 0.02, 2.0, "unrolled braid-thread length L")
_N = Param("turns", "-", 1.6, 0.2, 30.0, "turns n of one thread around the muscle")


@register_model
class GaylordModel(StaticForceModel):
    """Ideal cylindrical McKibben muscle, thesis eq. 3.10 (Gaylord 1958; Chou & Hannaford 1996).

    ``T = p (3 l^2 - L^2) / (4 pi n^2)`` via :func:`pamtune.models.muscle.pressure_tension`.
    Defaults are the thesis's Table 1 geometry (l0 = 0.127 m, L = 0.145 m, n = 1.6).
    """

    name = "gaylord"
    summary = "ideal cylinder (Gaylord / Chou-Hannaford, eq. 3.10)"
    PARAMS = (
        _L, _N,
        Param("rest_length_m", "m", 0.127, 0.01, 2.0,
              "rest length l0 (for contraction ratios; does not change the force)", fit=False),
    )

    def _check(self) -> None:
        v = self._values
        if v["rest_length_m"] >= v["thread_length_m"]:
            raise ConfigError(f"{self.name}.rest_length_m", v["rest_length_m"],
                              f"less than thread_length_m = {v['thread_length_m']:g} m")

    def raw_force(self, p_gauge: np.ndarray, l: np.ndarray) -> np.ndarray:
        v = self._values
        return pressure_tension(p_gauge, l, v["thread_length_m"], v["turns"])


@register_model
class TonduLopezModel(StaticForceModel):
    """Tondu & Lopez (2000) model in contraction-ratio form with end-effect correction.

    ``T = pi r0^2 p [a (1 - k(p) eps)^2 - b]``, ``a = 3 / tan^2(alpha0)``,
    ``b = 1 / sin^2(alpha0)``, ``eps = (l0 - l) / l0``, ``k(p) = k0 + k_a exp(-p / k_p)``.

    With ``k = 1`` it equals the ideal cylinder of rest radius ``r0`` and rest braid angle
    ``alpha0``. ``l0`` is not fitted by default: with a constant ``k`` the model is a quadratic in
    ``l`` with three coefficients, and ``l0`` and ``k`` cannot be told apart.
    """

    name = "tondu-lopez"
    summary = "Tondu-Lopez, contraction-ratio form with pressure-dependent end correction k(p)"
    PARAMS = (
        Param("rest_radius_m", "m", 0.01, 0.001, 0.1, "rest radius r0 of the braid"),
        Param("rest_braid_angle_deg", "deg", 25.0, 5.0, 54.0, "rest braid angle alpha0"),
        Param("rest_length_m", "m", 0.3, 0.01, 2.0, "rest length l0", fit=False),
        Param("k0", "-", 1.0, 0.3, 5.0, "end-effect correction factor at high pressure"),
        Param("k_a", "-", 0.0, 0.0, 20.0, "extra correction at low pressure"),
        Param("k_p_pa", "Pa", 1e5, 1e3, 1e7, "pressure scale of the correction's decay"),
    )

    def k(self, p_gauge: Any) -> np.ndarray:
        """Correction factor ``k(p) = k0 + k_a exp(-p / k_p)`` [-]."""
        v = self._values
        return v["k0"] + v["k_a"] * np.exp(-np.asarray(p_gauge, float) / v["k_p_pa"])

    def raw_force(self, p_gauge: np.ndarray, l: np.ndarray) -> np.ndarray:
        v = self._values
        return tondu_lopez_tension(p_gauge, l, v["rest_length_m"], v["rest_radius_m"], v["rest_braid_angle_deg"],
                                   v["k0"], v["k_a"], v["k_p_pa"])

    def muscle_fragment(self) -> dict[str, float] | None:
        v = self._values
        a0 = math.radians(v["rest_braid_angle_deg"])
        L = v["rest_length_m"] / math.cos(a0)
        n = L * math.sin(a0) / (2 * PI * v["rest_radius_m"])
        return {"rest_length_m": v["rest_length_m"], "thread_length_m": L, "turns": n}


def mooney_rivlin_tube_energy_derivative(l: np.ndarray, l0: float, L: float, n: float,
                                         t0: float, c10: float, c01: float) -> np.ndarray:
    """dE/dl [N] of a thick-walled incompressible Mooney-Rivlin bladder inside the braid.

    The bladder is stress free at length ``l0``, its outer radius equal to the braid radius
    ``D(l0)/2`` and its wall ``t0`` thick. At length ``l`` the outer radius follows the braid,
    ``r_o = D(l)/2``, the axial stretch is ``lambda1 = l/l0`` and incompressibility gives every
    material radius ``R`` the current radius ``r^2 = r_o^2 - (R_o^2 - R^2) l0 / l``; the
    circumferential stretch is ``lambda2 = r / R`` and ``lambda3 = 1/(lambda1 lambda2)``.
    ``E = int_{R_i}^{R_o} W 2 pi R l0 dR`` with ``W = C10 (I1 - 3) + C01 (I2 - 3)``; the
    derivative is analytic, the radial integral uses 6-point Gauss-Legendre quadrature.

    Parameters
    ----------
    l : ndarray
        Muscle length [m].
    l0, L, n : float or ndarray
        Bladder rest length [m], braid-thread length [m], turns [-] (arrays broadcast with
        ``l``, so that many designs are evaluated at once).
    t0 : float or ndarray
        Rest wall thickness [m].
    c10, c01 : float or ndarray
        Mooney-Rivlin constants [Pa].

    Returns
    -------
    ndarray
        ``dE/dl`` [N]: negative below ``l0`` (the bladder resists contraction), positive above.
    """
    l = np.asarray(l, dtype=float)
    out = mooney_rivlin_dedl(l, l0, L, n, t0, c10, c01)
    return np.asarray(out, dtype=float) * np.ones(np.shape(l))


@register_model
class KluteHannafordModel(StaticForceModel):
    """Klute & Hannaford (2000): ideal cylinder minus the Mooney-Rivlin bladder's elastic energy.

    ``T = pressure_tension(p, l, L, n) + dE/dl`` (tension positive; see
    :func:`mooney_rivlin_tube_energy_derivative`). The wall thickness is not fitted by default:
    the energy scales almost as ``t0 * C``, so ``t0`` and the Mooney-Rivlin constants are nearly
    confounded.
    """

    name = "klute-hannaford"
    summary = "ideal cylinder + thick-walled Mooney-Rivlin bladder (Klute-Hannaford)"
    PARAMS = (
        _L, _N,
        Param("rest_length_m", "m", 0.127, 0.01, 2.0, "length l0 at which the bladder is stress free"),
        Param("wall_thickness_m", "m", 1.5e-3, 1e-4, 1e-2, "bladder wall thickness t0", fit=False),
        Param("c10_pa", "Pa", 1.5e5, 0.0, 2e7, "Mooney-Rivlin C10"),
        Param("c01_pa", "Pa", 1e4, 0.0, 2e7, "Mooney-Rivlin C01"),
    )

    def _check(self) -> None:
        v = self._values
        if v["rest_length_m"] >= v["thread_length_m"]:
            raise ConfigError(f"{self.name}.rest_length_m", v["rest_length_m"],
                              f"less than thread_length_m = {v['thread_length_m']:g} m")

    def elastic_tension(self, l: Any) -> np.ndarray:
        """The bladder's contribution ``dE/dl`` [N] to the tension."""
        v = self._values
        return mooney_rivlin_tube_energy_derivative(
            np.asarray(l, float), v["rest_length_m"], v["thread_length_m"], v["turns"],
            v["wall_thickness_m"], v["c10_pa"], v["c01_pa"])

    def raw_force(self, p_gauge: np.ndarray, l: np.ndarray) -> np.ndarray:
        v = self._values
        return klute_hannaford_tension(p_gauge, l, v["thread_length_m"], v["turns"], v["rest_length_m"],
                                       v["wall_thickness_m"], v["c10_pa"], v["c01_pa"])


@register_model
class ElasticModel(StaticForceModel):
    """pamtune's bladder-elastic model with a pressure correction (Martens-Boblan-style).

    ``T = pressure_tension(p, l, L, n) (1 - beta p) - F_s tanh((l0 - l)/delta) - k_s (l0 - l)``.

    Physically: the ideal cylinder's pressure force, reduced in proportion to pressure by
    ``beta`` (braid stretch and end caps take a growing share of the load), minus the
    resistance of the bladder, which for a rubber tube inflated by the braid rises quickly
    with circumferential stretch and then saturates (the tube-inflation plateau); ``k_s`` adds
    a residual linear stiffness. Not the published Martens & Boblan (2017) equation.
    """

    name = "elastic"
    summary = "ideal cylinder x (1 - beta p) - saturating bladder resistance (pamtune)"
    PARAMS = (
        _L, _N,
        Param("rest_length_m", "m", 0.127, 0.01, 2.0, "rest length l0 (bladder resistance zero)"),
        Param("beta_per_pa", "1/Pa", 0.0, -1e-6, 1e-6, "pressure correction of the effective area"),
        Param("bladder_force_n", "N", 0.0, 0.0, 1e5, "saturating bladder resistance F_s"),
        Param("bladder_length_m", "m", 0.005, 1e-4, 0.5, "contraction delta over which it builds"),
        Param("bladder_stiffness_n_per_m", "N/m", 0.0, -1e6, 1e6, "residual linear stiffness k_s"),
    )

    def _check(self) -> None:
        v = self._values
        if v["rest_length_m"] >= v["thread_length_m"]:
            raise ConfigError(f"{self.name}.rest_length_m", v["rest_length_m"],
                              f"less than thread_length_m = {v['thread_length_m']:g} m")

    def elastic_tension(self, l: Any) -> np.ndarray:
        """The bladder's contribution [N] (negative below the rest length)."""
        v = self._values
        dl = v["rest_length_m"] - np.asarray(l, float)
        return -v["bladder_force_n"] * np.tanh(dl / v["bladder_length_m"]) - v["bladder_stiffness_n_per_m"] * dl

    def raw_force(self, p_gauge: np.ndarray, l: np.ndarray) -> np.ndarray:
        v = self._values
        return elastic_model_tension(p_gauge, l, v["thread_length_m"], v["turns"], v["rest_length_m"],
                                     v["beta_per_pa"], v["bladder_force_n"], v["bladder_length_m"],
                                     v["bladder_stiffness_n_per_m"])


def ideal_zero_force_length(model: StaticForceModel) -> float | None:
    """``L / sqrt(3)`` for models with a braid thread length, else ``None``."""
    frag = model.muscle_fragment()
    return None if frag is None else float(zero_force_length(frag["thread_length_m"]))


def parse_param_assignments(items: Iterable[str], field: str) -> dict[str, str]:
    """Parse ``["a=1", "b=2:3"]`` into ``{"a": "1", "b": "2:3"}`` (CLI helper)."""
    out: dict[str, str] = {}
    for it in items:
        if "=" not in it:
            raise ConfigError(field, it, "NAME=VALUE")
        k, v = it.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def check_param_names(model_name: str, names: Mapping[str, Any] | Iterable[str], field: str) -> None:
    """Raise ConfigError if a name is not a parameter of ``model_name``."""
    cls = model_class(model_name)
    for k in names:
        if k not in cls.param_names():
            raise ConfigError(field, k, f"a parameter of {model_name}: {', '.join(cls.param_names())}")
