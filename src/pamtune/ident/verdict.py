"""Can a dynamic fit be trusted? Checks of a recording before the fit and of the result after it.

``pamtune fit dynamic`` runs :func:`check_recordings` before the work (a recording without a
set-point step identifies nothing: exit 2, one line) and :func:`dynamic_problems` after it
(printed on stderr, exit status 3). The static fit's checks are in
:attr:`pamtune.ident.static_fit.FitResult.problems`.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

from ..errors import DataError

#: A parameter whose standard error exceeds this fraction of its value is "not identified".
MAX_REL_STDERR = 1.0
#: Above this reduced chi-square (with a known noise level) the model does not explain the data.
MAX_REDUCED_CHI2 = 100.0
#: Above this RMS error, in % of the step, the fitted response does not follow the recording.
MAX_RMS_PCT = 10.0


def check_recordings(recordings: Sequence[Any]) -> None:
    """Raise :class:`~pamtune.errors.DataError` if no experiment of ``recordings`` has a step.

    An experiment's step is its final set-point minus its first (the output it rests at before
    the step). With no step anywhere the closed loop stays at rest and nothing is identifiable.
    """
    steps = [(r.source, e.name, e.step_size, e.initial_y) for r in recordings for e in r.experiments]
    if steps and all(not (s > 0) for _src, _n, s, _y in steps):
        src, _n, _s, y0 = steps[0]
        raise DataError(f"{src}: no set-point step in any experiment (the set-point stays at {y0:.6g}): a fit "
                        "needs a step; the first rows must hold the set-point before the step (the initial "
                        "output), or give '# step_time_s = ...' with a set-point column that changes")


def dynamic_problems(fit: Any) -> list[str]:
    """Why a :class:`~pamtune.ident.dynamic.DynamicFit` cannot be trusted (empty: nothing found).

    Flags: an experiment without a step (its error in % of the step is undefined), a
    rank-deficient Jacobian, a parameter whose standard error exceeds :data:`MAX_REL_STDERR` of
    its value, a reduced chi-square above :data:`MAX_REDUCED_CHI2` with a given or estimated
    noise level, and an RMS error above :data:`MAX_RMS_PCT` % of the step.
    """
    out: list[str] = []
    nostep = [k for k, v in fit.rms_pct.items() if k != "all" and not math.isfinite(v)]
    if nostep:
        out.append(f"experiment(s) {', '.join(map(str, nostep))} have no set-point step: their fit error is "
                   "undefined and they identify nothing")
    if fit.rank_deficient:
        out.append("rank-deficient Jacobian: some combination of the fitted parameters does not change the "
                   "response (fit fewer parameters or record other steps)")
    for k, v in fit.estimates.items():
        se = fit.stderr.get(k, math.nan)
        if not math.isfinite(se) or (v != 0 and se > MAX_REL_STDERR * abs(v)) or (v == 0 and se > 0):
            out.append(f"{k} is not identified: {v:.6g} +- {se:.3g}")
    chi2 = fit.reduced_chi2
    src = str(fit.sigma.get("position_source", ""))
    if not math.isfinite(chi2) or (not src.startswith("floor") and chi2 > MAX_REDUCED_CHI2):
        out.append(f"the model does not explain the recording: reduced chi-square {chi2:.3g} (about 1 when the "
                   f"residuals are the recording's noise, {fit.sigma.get('position', math.nan):.3g} {src})")
    rp = fit.rms_pct.get("all", math.nan)
    if math.isfinite(rp) and rp > MAX_RMS_PCT:
        out.append(f"the fitted response misses the recording by {rp:.3g} % of the step (RMS)")
    return out


__all__ = ["check_recordings", "dynamic_problems", "MAX_REL_STDERR", "MAX_REDUCED_CHI2", "MAX_RMS_PCT"]
