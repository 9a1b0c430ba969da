"""The virtual bench plant: one lane of the simulator's physics, advanced in real time (or faster).

:func:`advance_lane` is a small numba function that steps lane 0 of a work matrix ``W`` (the
simulator's layout, :mod:`pamtune.sim.kernel`) by ``k`` physics steps of ``dt`` with given valve
duties, calling :func:`pamtune.sim.kernel.lane_plant` (PWM, valves, muscle, load, health): the
virtual bench and the simulator share one definition of every equation. :class:`VirtualPlant`
wraps it: parameters from :func:`pamtune.sim.pack.pack`, initial state from
:func:`pamtune.sim.kernel.lane_init`, run-to-run variation applied to the parameter rows.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..params import ParameterSet
from ..sim import cache as _cache
from ..sim import kernel as K
from ..params.spec import KERNEL_INDEX
from ..sim.pack import derive, options, pack

_advance = None


def _compile() -> Any:
    global _advance
    if _advance is None:
        import numba

        plant = K.lane_plant
        layout_id = _cache.LAYOUT_ID

        @numba.njit(cache=True, error_model="numpy")
        def advance(W, t, dt, k, duty_fill, duty_exh, method, law):  # pragma: no cover - compiled
            W[K.S_DF, 0] = duty_fill
            W[K.S_DE, 0] = duty_exh
            for s in range(k):
                plant(W, 0, t + s * dt, dt, method, law, False, -1)
            return t + k * dt, layout_id

        # the same digest of everything compiled as the simulator's kernel (pamtune.sim.cache)
        _cache.drop_stale_cache(advance)
        _advance = advance
    return _advance


def advance_lane(W: np.ndarray, t: float, dt: float, k: int, duty_fill: float, duty_exh: float,
                 method: int, law: int) -> float:
    """Advance lane 0 of ``W`` by ``k`` steps of ``dt`` at fixed duties; returns the new time.

    Parameters
    ----------
    W : ndarray
        ``(N_ROWS, 1)`` work matrix (parameter rows then state rows, :mod:`pamtune.sim.kernel`).
    t, dt : float
        Current plant time and physics step [s].
    k : int
        Number of steps.
    duty_fill, duty_exh : float
        PWM duties of the fill and exhaust valves, in [0, 1].
    method, law : int
        Integration method and valve law codes (:func:`pamtune.sim.pack.options`).

    Raises
    ------
    pamtune.sim.cache.StaleKernelError
        The compiled stepper is for another layout even after recompiling (it is recompiled once,
        after deleting its cached machine code, when its layout differs from the imported code's).
    """
    t_new, _ = _checked()(W, float(t), float(dt), int(k), float(duty_fill), float(duty_exh), int(method), int(law))
    return float(t_new)


_layout_ok = False


def _checked() -> Any:
    """The compiled stepper, its layout checked at its first use in this process: a stepper built
    for another layout has its cached machine code deleted and is compiled again."""
    global _advance, _layout_ok
    fn = _compile()
    if not _layout_ok:
        probe = (np.zeros((K.N_ROWS, 1)), 0.0, 1e-4, 0, 0.0, 0.0, 0, 0)  # no step taken
        with _cache.CompileNotice(fn, "the virtual bench's plant stepper"):
            _, reported = fn(*probe)
        if reported != _cache.LAYOUT_ID:
            _cache.drop_cache(fn)
            _advance = None
            fn = _compile()
            with _cache.CompileNotice(fn, "the virtual bench's plant stepper"):
                _, reported = fn(*probe)
            _cache.check_layout(reported, "virtual-bench stepper")
        _layout_ok = True
    return fn


class VirtualPlant:
    """One simulated muscle + valves + load, advanced on demand.

    Parameters
    ----------
    params : ParameterSet
        The system (a ``[controller]`` table is ignored: the bench's PID runs outside).
    """

    def __init__(self, params: ParameterSet):
        self.params = params
        self.P0 = pack(params, n=1)[0]
        opts, dt = options(params)
        self.dt = dt
        self.method = int(opts[K.OPT_METHOD])
        self.law = int(opts[K.OPT_LAW])
        self.W = np.zeros((K.N_ROWS, 1))
        self.t = 0.0
        self.duties = (0.0, 0.0)
        self.reset_state()
        # compile (or load from the cache) now, not inside the first control tick
        advance_lane(self.W.copy(), 0.0, self.dt, 0, 0.0, 1.0, self.method, self.law)

    def reset_state(self, start_offset: float = 0.0) -> None:
        """Put the plant at rest at its initial position (plus ``start_offset`` in output units)."""
        P = self.P0.copy()
        if start_offset:
            from ..sim.equilibrium import holding_gas_mass
            q0 = P[K.I_Q0] + start_offset / P[K.I_SCALE]
            P[K.I_Q0] = q0
            P[K.I_M0] = holding_gas_mass(P, float(q0))
        self.W[:K.N_PARAMS, 0] = P
        R = np.zeros(1, dtype=np.uint64)
        buf = np.zeros((1, 1))
        K.lane_init(self.W, R, buf, 0, np.uint64(1))

    def vary(self, supply_factor: float = 1.0, friction_factor: float = 1.0) -> None:
        """Apply run-to-run variation (relative to the nominal set) to the supply pressure and the
        friction (the muscle's dashpot and, for the arm, the joint's), through the simulator's one
        derivation of the kernel rows (:func:`pamtune.sim.pack.derive`); the state is kept."""
        P = self.W[:K.N_PARAMS, 0].copy()
        for key, factor in (("supply.gauge_pressure_pa", supply_factor), ("muscle.damping_n_s_per_m", friction_factor),
                            ("load.joint_damping_n_m_s_per_rad", friction_factor)):
            P[KERNEL_INDEX[key]] = self.P0[KERNEL_INDEX[key]] * factor
        derive(P, self.params, initial_state=False)
        self.W[:K.N_PARAMS, 0] = P

    def set_duties(self, fill: float, exhaust: float) -> None:
        """Valve commands from now on."""
        self.duties = (min(max(float(fill), 0.0), 1.0), min(max(float(exhaust), 0.0), 1.0))

    def advance_to(self, t_target: float) -> None:
        """Step the physics (at ``dt``) until the plant time reaches ``t_target``."""
        k = int(math.floor((t_target - self.t) / self.dt + 1e-9))
        if k > 0:
            self.t = advance_lane(self.W, self.t, self.dt, k, self.duties[0], self.duties[1], self.method, self.law)

    @property
    def y(self) -> float:
        """True output (m, or deg for the arm)."""
        return float(self.W[K.S_Q, 0] * self.W[K.I_SCALE, 0])

    @property
    def pressure_pa(self) -> float:
        """Gauge pressure of the muscle [Pa] in the current state."""
        W = self.W
        P, _T = K.muscle_state(W[K.S_Q, 0], W[K.S_QD, 0], W[K.S_M, 0], W, 0)
        return float(P - W[K.I_PATM, 0])

    @property
    def healthy(self) -> bool:
        """False once the state diverged or the muscle left its geometry."""
        return int(self.W[K.S_STATUS, 0]) < K.STATUS_DIVERGED


__all__ = ["advance_lane", "VirtualPlant"]
