"""The shipped rig B description on a recording unlike the shared one (issue 13's kept recordings:
other PWM values, another supply, two fill/vent repetitions in one file): nothing in the rig or
the reader is tied to the shared file's rows, times or values."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pamtune.rigs.fit import validate_rig
from pamtune.rigs.recording import read_recording
from pamtune.rigs.rig import load_rig
from pamtune.rigs.simulate import replay

RIG_B = Path(__file__).resolve().parents[1] / "examples" / "real" / "aarl-pwm" / "rig.toml"


def _aarl_like(path: Path) -> Path:
    """Two repetitions (idle 0.2 s, fill PWMi = 128 for 1.5 s, vent PWMe = 200 for 0.8 s) in the AARL
    file's format: ``" ,  "`` separators, time in ms under a "(s)" header, psi, 19-21 ms sampling."""
    rows, t = [], 5000
    rng = np.random.default_rng(4)
    for rep in (1, 2):
        for dur, pi, pe in ((0.2, 0, 0), (1.5, 128, 0), (0.8, 0, 200)):
            end = t + dur * 1e3
            while t < end:
                rows.append(f"1 ,  {rep} ,  {int(t)} ,  {pi} ,  {pe} ,  0.00 ,  0.00 ,  0.00")
                t += int(rng.integers(19, 22))
    path.write_text("MS, MPT, t (s), PWMi, PWMe, Pressure (Psi), LW (V), Displacement (mm)\n" + "\n".join(rows) + "\n")
    return path


def test_rig_b_on_another_recording_reestimates_its_supply(tmp_path):
    rig = load_rig(RIG_B)
    rec = read_recording(str(_aarl_like(tmp_path / "S002P001.TXT")), rig.recording)
    ph = rec.phases()
    starts = [k for k in range(1, len(ph)) if ph[k] != ph[k - 1]]
    assert [ph[k] for k in starts] == ["vent", "fill", "vent"]        # both repetitions found from the PWM columns
    truth = rig.with_values({"valves.supply_pressure_pa": 4.2e5})     # another supply than the rig file's
    sim = replay(truth, rec).signals
    rec.signals["pressure"], rec.signals["position"] = sim["pressure"], sim["position"]
    v = validate_rig(rig, rec, part="all")
    assert list(v["reestimated"]) == ["valves.supply_pressure_pa"]
    assert v["reestimated"]["valves.supply_pressure_pa"]["value"] == pytest.approx(4.2e5, rel=1e-3)
    assert v["signals"]["pressure"]["nrmse"] < 1e-3 and v["signals"]["position"]["nrmse"] < 1e-3
    fixed = validate_rig(rig, rec, part="all", reestimate=False)       # the supply is what differs
    assert fixed["signals"]["pressure"]["nrmse"] > 0.05
    assert set(v["transients"]) >= {"fill", "vent"}
