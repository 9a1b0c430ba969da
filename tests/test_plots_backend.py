"""Library plots draw on matplotlib.figure.Figure: importing pamtune and plotting leaves the caller's
matplotlib backend and pyplot alone (issue 11 item 5; ruff's TID251 bans matplotlib.use in src)."""
from __future__ import annotations

import subprocess
import sys

PROBE = r"""
import sys
import matplotlib
matplotlib.use("svg")                      # the caller's choice
import pamtune
from pamtune.ident import static_fit as sf
from pamtune.models.force_models import get_model

r = pamtune.simulate("thesis-table1", kp=778.2, ki=33.0, kd=16.2, duration_s=0.3)
fig = r.plot(sys.argv[1] + "/step.png")
data = sf.packaged_festo_map()
sf.plot_fit(get_model("elastic"), data, None, sys.argv[1] + "/fit.png")
assert type(fig).__module__ == "matplotlib.figure", type(fig)
assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
assert "matplotlib.pyplot" not in sys.modules, "a library plot imported pyplot"
print("ok")
"""


def test_plots_keep_the_callers_backend_and_avoid_pyplot(tmp_path):
    p = subprocess.run([sys.executable, "-c", PROBE, str(tmp_path)], capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip() == "ok"
    for name in ("step.png", "fit.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
