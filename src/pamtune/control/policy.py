"""A small neural-network control law (an MLP policy) beside the PID.

The policy maps scaled features of the loop to the command::

    x = [e / y_s,  I / (y_s t_s),  D t_s / y_s,  sp / y_s,  (p / p_s)]    (p only where the plant
                                                                         measures a pressure)
    h1 = tanh(W1 x + b1)          (H1 units)
    h2 = tanh(W2 h1 + b2)         (H2 units)
    u  = u_lim tanh(w3 . h2 + b3 + w_lin . x)

with ``e = sp - y`` the error, ``I`` its integral (``I += e Ts`` every controller sample, clipped
to ``|I| <= i_clip y_s t_s``), ``D`` its derivative filtered exactly as the PID's
(:func:`pamtune.control.pid.pid_update`: ``D_k = a D_{k-1} + (1 - a)(e_k - e_{k-1})/Ts``, ``a =
tf/(tf + Ts)`` from ``controller.derivative_filter_s``; on the measurement ``-y`` when
``controller.derivative = "measurement"``; 0 on the first sample), ``sp`` the set-point and ``p``
the plant's measured pressure [Pa] (its ``peak`` output when that is a pressure). The fixed
scales are stored with the weights:

=========  =====================================================  ============================
scale      meaning                                                default
=========  =====================================================  ============================
``y_s``    output scale (measurement units)                       ``|scenario.setpoint|``
``t_s``    time scale [s] of the integral and derivative          0.1 s
``p_s``    pressure scale [Pa]                                    1e5 Pa (1 bar)
``i_clip`` clip of the scaled integral                            10
=========  =====================================================  ============================

The linear path ``w_lin . x`` lets the policy represent a saturated PI(D) law exactly: with
``w_lin = (kp y_s, ki y_s t_s, kd y_s / t_s, 0, 0) / u_lim`` and the hidden layers' output weights
at zero, ``u = u_lim tanh(PID/u_lim)``, so a policy can start from the set's PID gains
(:meth:`MLPSpec.initial`). Every weight lives in one flat vector (:meth:`MLPSpec.unflatten`)
so the optimisers of :mod:`pamtune.optim` and CMA-ES optimise it as any parameter vector.

File format (:meth:`Policy.save` / :func:`load`): an ``.npz`` with ``weights`` (flat, float64),
``spec`` (a JSON string: ``kind = "mlp"``, ``n_in``, ``hidden`` (H1, H2), ``features``, the scales
``y_s``, ``t_s``, ``p_s``, ``i_clip``, ``u_lim``, ``plants`` (the plant names it was trained on),
``version``) -- numpy only, no torch: the bench board loads it with ``numpy.load``.

Cost of one control step: :meth:`PolicyController.update` (numpy) and the compiled harness law
(``law="mlp"`` of :func:`pamtune.plants.simulate_batch`), measured in docs/control.md.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import ConfigError
from ..models._jit import physics

FEATURES_BASE = ("error", "integral", "derivative", "setpoint")
FORMAT_VERSION = 1


@dataclass(frozen=True)
class MLPSpec:
    """Shape and fixed scales of an MLP policy (see the module docstring).

    Parameters
    ----------
    n_in : int
        Features: 4 (error, integral, derivative, set-point) or 5 (and pressure).
    hidden : (int, int)
        Units of the two tanh layers.
    y_s, t_s, p_s, i_clip : float
        Output scale [measurement units], time scale [s], pressure scale [Pa], integral clip.
    u_lim : float
        Command range ``|u| <= u_lim`` (``controller.output_limit``).
    plants : tuple of str
        Plants the policy is meant for (informative; checked on load by :func:`check_plant`).
    """

    n_in: int = 4
    hidden: tuple[int, int] = (8, 8)
    y_s: float = 1.0
    t_s: float = 0.1
    p_s: float = 1e5
    i_clip: float = 10.0
    u_lim: float = 1.0
    plants: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if self.n_in not in (4, 5):
            raise ConfigError("policy.n_in", self.n_in, "4 (error, integral, derivative, set-point) or 5 (and pressure)")
        h = tuple(int(v) for v in self.hidden)
        if len(h) != 2 or min(h) < 1 or max(h) > 64:
            raise ConfigError("policy.hidden", self.hidden, "two layer sizes in 1..64")
        object.__setattr__(self, "hidden", h)
        for name in ("y_s", "t_s", "p_s", "i_clip", "u_lim"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError(f"policy.{name}", v, "a finite number > 0")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "plants", tuple(self.plants))

    # ---- layout of the flat vector: W1 (H1, n), b1, W2 (H2, H1), b2, w3 (H2), b3, w_lin (n)
    @property
    def n_weights(self) -> int:
        n, (h1, h2) = self.n_in, self.hidden
        return h1 * n + h1 + h2 * h1 + h2 + h2 + 1 + n

    @property
    def features(self) -> tuple[str, ...]:
        return FEATURES_BASE + (("pressure",) if self.n_in == 5 else ())

    def unflatten(self, w: np.ndarray) -> dict[str, np.ndarray]:
        """The named arrays of the flat vector ``w`` (views)."""
        w = np.asarray(w, dtype=float)
        if w.shape != (self.n_weights,):
            raise ConfigError("policy weights", f"shape {w.shape}", f"({self.n_weights},) for {self.describe()}")
        n, (h1, h2) = self.n_in, self.hidden
        out, k = {}, 0
        for name, shape in (("W1", (h1, n)), ("b1", (h1,)), ("W2", (h2, h1)), ("b2", (h2,)), ("w3", (h2,)),
                            ("b3", (1,)), ("w_lin", (n,))):
            size = int(np.prod(shape))
            out[name] = w[k:k + size].reshape(shape)
            k += size
        return out

    def initial(self, kp: float = 0.0, ki: float = 0.0, kd: float = 0.0, *, seed: int | None = 0,
                hidden_std: float = 0.3) -> np.ndarray:
        """A starting weight vector: the linear path set to the saturated PID ``(kp, ki, kd)``
        (module docstring), the hidden layers random (``N(0, hidden_std^2 / fan_in)``, seeded), the
        output weights of the hidden path 0 -- so the policy starts as that PID."""
        w = np.zeros(self.n_weights)
        a = self.unflatten(w)
        rng = np.random.default_rng(seed)
        n, (h1, _h2) = self.n_in, self.hidden
        a["W1"][:] = rng.normal(0.0, hidden_std / math.sqrt(n), a["W1"].shape)
        a["W2"][:] = rng.normal(0.0, hidden_std / math.sqrt(h1), a["W2"].shape)
        lin = a["w_lin"]
        lin[0] = kp * self.y_s / self.u_lim
        lin[1] = ki * self.y_s * self.t_s / self.u_lim
        lin[2] = kd * self.y_s / self.t_s / self.u_lim
        return w

    def scales(self) -> np.ndarray:
        """``[y_s, t_s, p_s, i_clip, u_lim]`` as the compiled harness takes them."""
        return np.array([self.y_s, self.t_s, self.p_s, self.i_clip, self.u_lim])

    def describe(self) -> str:
        return f"MLP {self.n_in}-{self.hidden[0]}-{self.hidden[1]}-1 ({self.n_weights} weights)"

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d.update(kind="mlp", hidden=list(self.hidden), plants=list(self.plants), features=list(self.features),
                 version=FORMAT_VERSION)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "MLPSpec":
        if d.get("kind") != "mlp":
            raise ConfigError("policy.kind", d.get("kind"), "'mlp'")
        if int(d.get("version", 0)) > FORMAT_VERSION:
            raise ConfigError("policy.version", d.get("version"), f"<= {FORMAT_VERSION} (a newer pamtune wrote it)")
        return cls(n_in=int(d["n_in"]), hidden=tuple(d["hidden"]), y_s=d["y_s"], t_s=d["t_s"], p_s=d["p_s"],
                   i_clip=d["i_clip"], u_lim=d["u_lim"], plants=tuple(d.get("plants", ())))


def pressure_output(plant) -> str | None:
    """The plant's measured pressure (its ``peak`` output when that is a pressure [Pa]), or None."""
    pk = getattr(plant, "peak", None)
    return pk[0] if pk is not None and "pressure" in pk[0] else None


def spec_for(params, hidden: Sequence[int] = (8, 8), *, t_s: float = 0.1, p_s: float = 1e5,
             i_clip: float = 10.0) -> MLPSpec:
    """The spec of a policy for a parameter set of any plant: the pressure feature where the plant
    measures one, ``y_s = |scenario.setpoint|`` (1 if 0), ``u_lim = controller.output_limit``."""
    from ..plants import load, plant_of

    p = load(params)
    pl = plant_of(p)
    sp = abs(float(p["scenario.setpoint"]))
    return MLPSpec(n_in=5 if pressure_output(pl) else 4, hidden=tuple(hidden), y_s=sp if sp > 0 else 1.0, t_s=t_s,
                   p_s=p_s, i_clip=i_clip, u_lim=float(p["controller.output_limit"]), plants=(pl.name,))


@physics
def mlp_forward(w, base, x0, x1, x2, x3, x4, n_in, h1n, h2n, u_lim, hbuf):
    """The MLP's command from the scaled features ``x0..x4`` (``x4`` unused when ``n_in = 4``),
    reading the flat weights at ``w[base:]``; ``hbuf`` is scratch of length ``h1n``. Compiled into
    the harness (the :class:`Policy` numpy path computes the same function)."""
    o_b1 = base + h1n * n_in
    o_w2 = o_b1 + h1n
    o_b2 = o_w2 + h2n * h1n
    o_w3 = o_b2 + h2n
    o_b3 = o_w3 + h2n
    o_lin = o_b3 + 1
    for j in range(h1n):
        r = base + j * n_in
        a = w[o_b1 + j] + w[r] * x0 + w[r + 1] * x1 + w[r + 2] * x2 + w[r + 3] * x3
        if n_in == 5:
            a += w[r + 4] * x4
        hbuf[j] = math.tanh(a)
    z = w[o_b3] + w[o_lin] * x0 + w[o_lin + 1] * x1 + w[o_lin + 2] * x2 + w[o_lin + 3] * x3
    if n_in == 5:
        z += w[o_lin + 4] * x4
    for j in range(h2n):
        r = o_w2 + j * h1n
        a = w[o_b2 + j]
        for k in range(h1n):
            a += w[r + k] * hbuf[k]
        z += w[o_w3 + j] * math.tanh(a)
    return u_lim * math.tanh(z)


@physics
def policy_features(e, y, e_prev, y_prev, integ, d_prev, sp, p, Ts, inv_Ts, a, first, d_on_meas, y_s, t_s, p_s,
                    i_clip):
    """One controller sample's features and the new integral and filtered derivative (the
    module docstring's definitions; the derivative filter is the PID's).

    Returns
    -------
    (x0, x1, x2, x3, x4, new_integ, new_d)
    """
    lim = i_clip * y_s * t_s
    ni = min(max(integ + e * Ts, -lim), lim)
    d_raw = -(y - y_prev) * inv_Ts if d_on_meas else (e - e_prev) * inv_Ts
    d_raw = 0.0 if first else d_raw
    d = a * d_prev + (1.0 - a) * d_raw if a > 0.0 else d_raw
    return e / y_s, ni / (y_s * t_s), d * t_s / y_s, sp / y_s, p / p_s, ni, d


class Policy:
    """An MLP policy: its :class:`MLPSpec` and one flat weight vector.

    Parameters
    ----------
    spec : MLPSpec
    weights : array (spec.n_weights,)
    meta : dict, optional
        Free-form provenance saved with the file (config, optimiser, budget, scores).
    """

    def __init__(self, spec: MLPSpec, weights: Any, meta: dict[str, Any] | None = None):
        self.spec = spec
        self.weights = np.array(weights, dtype=float).reshape(-1)
        self._a = spec.unflatten(self.weights)
        self.meta = dict(meta or {})

    def forward(self, x: np.ndarray) -> float:
        """The command for one feature vector ``x`` (length ``n_in``), numpy."""
        a = self._a
        h1 = np.tanh(a["W1"] @ x + a["b1"])
        h2 = np.tanh(a["W2"] @ h1 + a["b2"])
        z = float(a["w3"] @ h2 + a["b3"][0] + a["w_lin"] @ x)
        return self.spec.u_lim * math.tanh(z)

    def controller(self, derivative_filter_s: float = 0.0, derivative: str = "error") -> "PolicyController":
        """A stateful controller running this policy (the bench's, and the reference of the tests)."""
        return PolicyController(self, derivative_filter_s=derivative_filter_s, derivative=derivative)

    def save(self, path: str | Path) -> Path:
        """Write the ``.npz`` file of the module docstring (numpy only)."""
        path = Path(path)
        with open(path, "wb") as fh:
            np.savez(fh, weights=self.weights, spec=np.array(json.dumps(self.spec.to_json())),
                     meta=np.array(json.dumps(self.meta, default=str)))
        return path

    def to_message(self) -> dict[str, Any]:
        """The policy as JSON-able arrays (what the bench client sends)."""
        return {"spec": self.spec.to_json(), "weights": [float(v) for v in self.weights]}

    @classmethod
    def from_message(cls, msg: Any) -> "Policy":
        """Inverse of :meth:`to_message` (checks shapes and finiteness)."""
        if not isinstance(msg, dict) or "spec" not in msg or "weights" not in msg:
            raise ConfigError("policy", type(msg).__name__, "a mapping with 'spec' and 'weights'")
        spec = MLPSpec.from_json(dict(msg["spec"]))
        w = np.asarray(msg["weights"], dtype=float)
        if w.shape != (spec.n_weights,) or not np.all(np.isfinite(w)):
            raise ConfigError("policy.weights", f"{w.size} values", f"{spec.n_weights} finite numbers")
        return cls(spec, w)


def load(path: str | Path) -> Policy:
    """Read a policy file written by :meth:`Policy.save`."""
    try:
        with np.load(Path(path), allow_pickle=False) as z:
            spec = MLPSpec.from_json(json.loads(str(z["spec"])))
            w = np.asarray(z["weights"], dtype=float)
            meta = json.loads(str(z["meta"])) if "meta" in z else {}
    except (OSError, KeyError, ValueError) as exc:
        raise ConfigError("policy file", str(path), f"a pamtune policy .npz ({exc})") from None
    return Policy(spec, w, meta)


def policy_batch(policy: Any, weights: Any, index: Any, n: int) -> tuple[MLPSpec, np.ndarray, np.ndarray]:
    """``(spec, weight matrix (k, n_weights), per-instance row index as floats (n,))`` of a batch
    (see :func:`pamtune.plants.simulate_batch`): checked shapes, finite weights, indices in range."""
    if isinstance(policy, Policy):
        spec, default = policy.spec, policy.weights[None, :]
    elif isinstance(policy, MLPSpec):
        spec, default = policy, None
    else:
        raise ConfigError("policy", type(policy).__name__, "a pamtune.control.policy.Policy or MLPSpec (law='mlp')")
    Wm = default if weights is None else np.atleast_2d(np.asarray(weights, dtype=float))
    if Wm is None:
        raise ConfigError("policy_weights", None, "a (k, n_weights) array with an MLPSpec policy")
    if Wm.ndim != 2 or Wm.shape[1] != spec.n_weights:
        raise ConfigError("policy_weights", f"shape {Wm.shape}", f"(k, {spec.n_weights}) for {spec.describe()}")
    if not np.all(np.isfinite(Wm)):
        raise ConfigError("policy_weights", "non-finite values", "finite numbers")
    k = Wm.shape[0]
    if index is None:
        if k not in (1, n):
            raise ConfigError("policy_index", None, f"an index per instance ({n}) when {k} weight rows are given")
        idx = np.arange(n) if k == n else np.zeros(n, dtype=int)
    else:
        idx = np.asarray(index)
        if idx.shape != (n,) or not np.issubdtype(idx.dtype, np.integer) or (n and (idx.min() < 0 or idx.max() >= k)):
            raise ConfigError("policy_index", f"shape {idx.shape}, dtype {idx.dtype}",
                              f"({n},) integers in 0..{k - 1}")
    return spec, np.ascontiguousarray(Wm), idx.astype(float)


class PolicyController:
    """Stateful policy controller for real-time loops, fed the measured ``dt`` (as
    :class:`pamtune.control.pid.PID`): the features of :func:`policy_features`, the numpy
    :meth:`Policy.forward`.

    Parameters
    ----------
    policy : Policy
    derivative_filter_s : float
        The derivative filter's time constant [s] (the PID's ``controller.derivative_filter_s``).
    derivative : {"error", "measurement"}
    """

    def __init__(self, policy: Policy, derivative_filter_s: float = 0.0, derivative: str = "error"):
        from .pid import derivative_filter_coefficient

        self.policy = policy
        self.tf = float(derivative_filter_s)
        self.d_on_meas = derivative == "measurement"
        self._coef = derivative_filter_coefficient
        self._x = np.zeros(policy.spec.n_in)
        self.reset()

    def reset(self) -> None:
        self.integ = 0.0
        self.e_prev = 0.0
        self.y_prev = 0.0
        self.d = 0.0
        self.first = True

    def update(self, setpoint: float, y: float, dt: float, pressure_pa: float = 0.0) -> float:
        """The command for measurement ``y`` taken ``dt`` seconds after the last (and the measured
        pressure [Pa] where the policy has that feature)."""
        s = self.policy.spec
        e = setpoint - y
        h = dt if dt > 0.0 else 1.0
        x0, x1, x2, x3, x4, self.integ, self.d = policy_features(
            e, y, self.e_prev, self.y_prev, self.integ, self.d, setpoint, pressure_pa, h, 1.0 / h,
            self._coef(self.tf, h), self.first | (dt <= 0.0), self.d_on_meas, s.y_s, s.t_s, s.p_s, s.i_clip)
        x = self._x
        x[0], x[1], x[2], x[3] = x0, x1, x2, x3
        if s.n_in == 5:
            x[4] = x4
        self.e_prev, self.y_prev, self.first = e, y, False
        return self.policy.forward(x)


__all__ = ["MLPSpec", "Policy", "PolicyController", "load", "spec_for", "policy_batch", "pressure_output", "mlp_forward",
           "policy_features", "FEATURES_BASE"]
