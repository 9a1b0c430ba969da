"""Real rigs: read a user's recordings as they are, fit the rig's unknowns, validate on others.

>>> from pamtune.rigs import load_rig, read_recording, fit_rig, validate_rig
>>> rig = load_rig("examples/real/dmsp10-regulator/rig.toml")
>>> rec = read_recording("../shared/data/real/static_threshold_...csv", rig.recording)
>>> fit = fit_rig(rig, rec, part="cycle:1")          # estimates, stderr, correlations, verdicts
>>> validate_rig(fit.rig, rec, part="cycle:2,4")["signals"]["position"]["nrmse"]

See ``docs/real_rigs.md``.
"""
from __future__ import annotations

from .fit import RigFit, fit_rig, validate_rig  # noqa: F401
from .recording import Recording, RecordingSpec, read_recording  # noqa: F401
from .rig import Rig, is_rig_file, load_rig  # noqa: F401
from .simulate import replay  # noqa: F401
