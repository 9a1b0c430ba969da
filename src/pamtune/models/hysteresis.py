"""Rate-independent hysteresis of a muscle: a Prandtl-Ishlinskii (PI) operator on the pressure.

Why this model
--------------
A braided muscle's hysteresis comes from dry friction between the braid threads and between the
braid and the bladder: quasi-static, nearly rate independent, with nested minor loops that close
and that forget the inner extremum once the input passes it (the wiping-out property). Three
candidates were weighed:

* **Tondu-Lopez friction** (a Coulomb force ``F_f(p)`` that switches sign with the velocity): one
  sharp switch per reversal. In a quasi-static staircase the muscle does not move while the
  friction changes sign, so the branches are joined by vertical jumps; the measured reversals of
  rig A (``docs/real_rigs.md``) are rounded over ~0.5 bar, which one switch cannot follow.
* **Maxwell-slip** (elasto-plastic elements in the force domain): rounded reversals, but its
  state is a set of element deflections in *length*, so a quasi-static equilibrium becomes an
  implicit problem at every sample.
* **Generalised Prandtl-Ishlinskii** (chosen): a weighted sum of play operators on the *pressure*,
  composed with the static equilibrium map of the muscle and its load (``p_eff = PI[p]``, stroke
  = equilibrium at ``p_eff``: the static nonlinearity makes it "generalised"). Each play of radius
  ``r`` is Coulomb friction expressed as a pressure equivalent; several radii give the rounded,
  Masing-like reversals of Maxwell-slip; the equilibrium stays explicit in ``p_eff``; rate
  independence, closing loops and wiping-out are properties of the operator (tested). The PI is
  the usual choice for this (e.g. Sun et al., Kosaki & Sano, on McKibben muscles).

The operator
------------
``play(x, y, r) = max(x - r, min(x + r, y))`` is one play (backlash) operator of radius ``r``
with previous output ``y``. The PI output is ``p_eff = sum_i w_i play(p, y_i, r_i)`` with
``sum_i w_i = 1``, so the operator keeps the pressure's scale (a long monotone rise gives
``p_eff = p - sum w_i r_i``). pamtune parametrises the radii with two numbers, the mean radius
``r`` [Pa] and a relative ``spread`` in [0, 1]: ``N`` radii evenly spaced over
``r (1 - spread) .. r (1 + spread)`` with equal weights (``spread = 0``: one play, sharp corners).
"""
from __future__ import annotations

import numpy as np

from ._jit import physics


@physics
def play(x, y, r):
    """One play operator: the new output for input ``x``, previous output ``y``, radius ``r >= 0``."""
    return np.maximum(x - r, np.minimum(x + r, y))


def pi_radii(radius, spread, n=8):
    """Radii [Pa] and weights [-] of the two-parameter PI operator (see module docstring)."""
    spread = float(min(max(spread, 0.0), 1.0))
    if n == 1 or spread == 0.0:
        return np.array([float(radius)]), np.array([1.0])
    frac = (np.arange(n) + 0.5) / n
    radii = radius * (1.0 - spread + 2.0 * spread * frac)
    return radii, np.full(n, 1.0 / n)


def pi_initial_state(x0, radii, state="virgin"):
    """Initial play outputs: ``virgin`` (all at ``x0``), ``ascending`` (``x0 - r``: the input has
    just risen to ``x0``) or ``descending`` (``x0 + r``)."""
    radii = np.asarray(radii, float)
    if state == "ascending":
        return x0 - radii
    if state == "descending":
        return x0 + radii
    return np.full(radii.shape, float(x0))


def pi_operator(x, radii, weights, y0=None):
    """Apply the PI operator to the input series ``x``.

    Parameters
    ----------
    x : array_like
        Input series (pressure [Pa]); only the order of the values matters (rate independent).
    radii, weights : array_like
        Play radii (same unit as ``x``) and weights (summing to 1 keeps the scale).
    y0 : array_like, optional
        Initial play outputs (default: virgin, all at ``x[0]``).

    Returns
    -------
    (ndarray, ndarray)
        The output series and the final play outputs (to continue a simulation).
    """
    x = np.asarray(x, float)
    radii = np.asarray(radii, float)
    weights = np.asarray(weights, float)
    y = pi_initial_state(x[0], radii) if y0 is None else np.array(y0, float)
    out = np.empty_like(x)
    for k in range(len(x)):
        y = play(x[k], y, radii)
        out[k] = float(np.dot(weights, y))
    return out, y
