"""Issue-10 faults of the CLI, reports, parameter sets, fits and design (items 15, 16, 18, 19, 20).

Each check runs real ``pamtune`` processes in a temporary folder, the way the issue reproduced
the fault, and says whether it still happens.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _run(*args: str, cwd: str | None = None, timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pamtune", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd, **kw)


def _one_line_error(p: subprocess.CompletedProcess, code: int = 2) -> tuple[bool, str]:
    ok = p.returncode == code and "Traceback" not in p.stderr and p.stderr.count("\n") == 1
    return ok, f"exit {p.returncode}: {p.stderr.strip()[:160]!r}"


# ---------------------------------------------------------------------------------------- 15
def check_arm_labels() -> tuple[bool, str]:
    """thesis-arm: its own box in tune, its units in params show, no Table 2 reason for kp."""
    shown = _run("params", "show", "thesis-arm", "--json")
    d = json.loads(shown.stdout)
    f = {r["key"]: r for r in d["fields"]}
    units_ok = all("unit" not in r["unit"] for r in d["fields"])
    reason_ok = "Table 2" not in f["controller.kp"]["reason"]
    t = _run("tune", "thesis-arm", "--budget", "6", "--batch", "6", "--duration", "0.5", "--optimizer",
             "random", "--json", timeout=300)
    box = json.loads(t.stdout)["bounds"]["kp"] if t.returncode == 0 else None
    ok = units_ok and reason_ok and box == [0.0, 0.01]
    return ok, f"units resolved: {units_ok}; kp reason cites Table 2: {not reason_ok}; tune kp box {box}"


def check_arm_demo_units() -> tuple[bool, str]:
    with tempfile.TemporaryDirectory() as d:
        cfg = Path(d) / "arm.toml"
        cfg.write_text('base = "thesis-arm"\n[scenario]\nduration_s = 1.0\n')
        p = _run("demo", "--config", str(cfg), "--out", str(Path(d) / "rep"), "--steps", "thesis,spread",
                 timeout=300)
        if p.returncode:
            return False, f"demo exit {p.returncode}: {p.stderr[-200:]}"
        text = (Path(d) / "rep" / "README.md").read_text()
    bad = [w for w in ("[m s]", "Table 1 model", "kp in [0, 5000]") if w in text]
    return not bad and "IAE [deg s]" in text, f"Table-1 words in the arm report: {bad or 'none'}"


# ---------------------------------------------------------------------------------------- 16
def check_missing_folder() -> tuple[bool, str]:
    with tempfile.TemporaryDirectory() as d:
        miss = str(Path(d) / "nonexistent" / "dir")
        cases = [("simulate", "--csv", f"{miss}/x.csv"), ("simulate", "--plot", f"{miss}/x.png"),
                 ("params", "write", "thesis-table1", f"{miss}/x.toml"),
                 ("design", "--force", "200N@20%", "--pressure-max", "6bar", "--length-max", "0.3m",
                  "--out", f"{miss}/x.toml"),
                 ("fit", "static", str(REPO / "src/pamtune/data/festo_dmsp20_300_force_map.csv"),
                  "--out", f"{miss}/x.toml")]
        bad = []
        for c in cases:
            ok, detail = _one_line_error(_run(*c))
            if not ok:
                bad.append(f"{' '.join(c[:2])}: {detail}")
    return not bad, "; ".join(bad) or f"{len(cases)} commands: exit 2, one line, before the work"


def check_broken_pipe() -> tuple[bool, str]:
    bad = []
    for args in (("params", "show", "thesis-table1", "--reasons"), ("params", "list"), ("--help",)):
        r, w = os.pipe()
        os.close(r)  # the reader (`head`) is gone
        try:
            p = subprocess.run([sys.executable, "-m", "pamtune", *args], stdout=w, stderr=subprocess.PIPE,
                               timeout=120)
        finally:
            os.close(w)
        err = p.stderr.decode()
        if "Traceback" in err or "BrokenPipe" in err or p.returncode not in (0, 141):
            bad.append(f"{' '.join(args)}: exit {p.returncode} {err[-120:]!r}")
    return not bad, "; ".join(bad) or "quiet on a closed pipe"


_HELP_SCRIPT = r"""
import argparse, contextlib, io, json
from pamtune.cli import build_parser, main
def walk(p, pre=()):
    yield pre, p
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for n, s in a.choices.items():
                yield from walk(s, pre + (n,))
bad, n = [], 0
for path, _ in walk(build_parser()):
    if not path:
        continue
    n += 1
    for argv, want in (([*path, "--help"], 0), ([*path, "--no-such-flag"], 2)):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as e:
                code = e.code
        text = out.getvalue() + err.getvalue()
        if code != want or "Traceback" in text or any(x in out.getvalue() for x in ("``", "::", "%%")) \
                or (want == 2 and not err.getvalue().startswith("usage: pamtune " + " ".join(path))):
            bad.append(" ".join(argv))
print(json.dumps({"n": n, "bad": bad}))
"""


def check_help_and_typos() -> tuple[bool, str]:
    """Every sub-command (one process walking the real parser): --help without RST, a mistyped
    flag under the sub-command's own usage, exit 2, no traceback."""
    p = subprocess.run([sys.executable, "-c", _HELP_SCRIPT], capture_output=True, text=True, timeout=120)
    if p.returncode:
        return False, p.stderr[-200:]
    d = json.loads(p.stdout.strip().splitlines()[-1])
    return not d["bad"], ", ".join(d["bad"]) or f"{d['n']} sub-commands clean"


# ---------------------------------------------------------------------------------------- 18
def check_fit_static_few_rows() -> tuple[bool, str]:
    src = (REPO / "src/pamtune/data/festo_dmsp20_300_force_map.csv").read_text().splitlines()
    rows = [r for r in src[1:] if float(r.split(",")[2]) > 0][19:80:20]
    with tempfile.TemporaryDirectory() as d:
        csv = Path(d) / "four.csv"
        csv.write_text("\n".join([src[0], *rows]) + "\n")
        p = _run("fit", "static", str(csv))
    ok = p.returncode == 3 and "underdetermined" in p.stderr and "unphysical" in p.stderr
    return ok, f"exit {p.returncode}; {p.stderr.strip().splitlines()[0][:150] if p.stderr.strip() else 'no message'}"


def check_fit_dynamic_no_step() -> tuple[bool, str]:
    with tempfile.TemporaryDirectory() as d:
        csv = Path(d) / "s.csv"
        _run("simulate", "--duration", "0.3", "--csv", str(csv))
        lines = [ln for ln in csv.read_text().splitlines() if not ln.startswith("0,") and "step_time" not in ln]
        (Path(d) / "n.csv").write_text("\n".join(lines) + "\n")
        return _one_line_error(_run("fit", "dynamic", str(Path(d) / "n.csv"), "--fit", "muscle.damping_n_s_per_m"))


def check_physical_limits() -> tuple[bool, str]:
    a = _one_line_error(_run("simulate", "--setpoint", "5"))
    b = _one_line_error(_run("design", "--force", "200N@20%", "--pressure-max", "600bar", "--stroke", "25%",
                             "--length-max", "0.3m"))
    return a[0] and b[0], f"setpoint 5: {a[1]}; 600 bar: {b[1]}"


# ---------------------------------------------------------------------------------------- 19
def check_simulate_csv_fits() -> tuple[bool, str]:
    with tempfile.TemporaryDirectory() as d:
        csv = Path(d) / "s.csv"
        _run("simulate", "--duration", "0.3", "--csv", str(csv))
        text = csv.read_text()
        p = _run("fit", "dynamic", str(csv), "--fit", "muscle.damping_n_s_per_m", "--starts", "1", "--json",
                 timeout=300)
    if p.returncode:
        return False, f"fit dynamic exit {p.returncode}: {p.stderr.strip()[:160]}"
    c = json.loads(p.stdout)["estimates"]["muscle.damping_n_s_per_m"]
    body = [ln for ln in text.splitlines() if not ln.startswith("#")][1:]  # after the header
    long_numbers = any(cell != "nan" and f"{float(cell):.9g}" != cell for ln in body for cell in ln.split(","))
    ok = abs(c / 100.0 - 1) < 1e-3 and "# columns: time_s [s]" in text and not long_numbers
    return ok, f"damping fitted {c:.6g} (simulated 100); units header: {'# columns:' in text}; numbers not %.9g: {long_numbers}"


def check_step_info_python_control() -> tuple[bool, str]:
    code = ("import pamtune,control as ct\n"
            "r=pamtune.simulate('thesis-table1',kp=778.1981,ki=33.0148,kd=16.2071,record=1)\n"
            "o=r.step_info();t=ct.step_info(r.y-r.metrics['y0'],r.t-r.t[0])\n"
            "print(o['Overshoot'],t['Overshoot'],r.metrics['overshoot_pct'])")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    if p.returncode:
        return False, p.stderr[-200:]
    ours, theirs, vs_sp = map(float, p.stdout.split())
    return abs(ours - theirs) <= 1e-9 * max(1.0, theirs), \
        f"Overshoot {ours:.4g} % (python-control {theirs:.4g} %; against the set-point it would be {vs_sp:.4g} %)"


# ---------------------------------------------------------------------------------------- 20
def check_schedule_readme() -> tuple[bool, str]:
    with tempfile.TemporaryDirectory() as d:
        p = _run("schedule", "thesis-table1", "--setpoints", "0.01,0.02", "--budget", "4", "--batch", "4",
                 "--no-joint", "--duration", "0.3", cwd=d, timeout=300)
    return p.returncode == 0, f"without --out: exit {p.returncode} {p.stderr.strip()[-120:]}"


def check_build_warnings() -> tuple[bool, str]:
    """Building pamtune (what `make demo` does) prints no setuptools deprecation warnings."""
    import shutil

    with tempfile.TemporaryDirectory() as d:
        for name in ("pyproject.toml", "README.md"):
            shutil.copy(REPO / name, d)
        shutil.copytree(REPO / "src", Path(d) / "src", ignore=shutil.ignore_patterns("*.egg-info", "__pycache__"))
        p = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--disable-pip-version-check",
                            ".", "-w", str(Path(d) / "whl")], capture_output=True, text=True, cwd=d, timeout=300)
    out = (p.stdout + p.stderr).strip()
    n = len(out.splitlines()) if out else 0
    return p.returncode == 0 and "Deprecat" not in out, f"pip wheel exit {p.returncode}, {n} lines of output"


def check_demo_report_without_tuning() -> tuple[bool, str]:
    with tempfile.TemporaryDirectory() as d:
        p = _run("demo", "--out", str(Path(d) / "r"), "--steps", "thesis,map", timeout=300)
        if p.returncode:
            return False, f"demo exit {p.returncode}"
        text = (Path(d) / "r" / "README.md").read_text()
    marked = "The tuned gains are marked" in text or "tuned gains marked" in text
    explained = "direct penalisation" in text and "category" in text
    return not marked and explained, f"'tuned gains are marked' without tuning: {marked}; Table 2 score explained: {explained}"


CHECKS = [
    ("15", "thesis-arm: own bounds, units, reasons", check_arm_labels),
    ("15", "thesis-arm demo report in degrees", check_arm_demo_units),
    ("16", "output path in a missing folder: one line, exit 2", check_missing_folder),
    ("16", "output piped into a closed reader", check_broken_pipe),
    ("20", "--help clean, typos under the sub-command's usage", check_help_and_typos),
    ("18", "fit static with fewer rows than parameters", check_fit_static_few_rows),
    ("18", "fit dynamic on a recording without a step", check_fit_dynamic_no_step),
    ("18", "set-point beyond the stroke, 600 bar", check_physical_limits),
    ("19", "simulate --csv is a recording fit dynamic reads", check_simulate_csv_fits),
    ("19", "step_info = python-control's", check_step_info_python_control),
    ("20", "README schedule example without --out", check_schedule_readme),
    ("20", "no setuptools deprecation warnings when building", check_build_warnings),
    ("20", "demo report: Table 2 score explained, nothing marked without tuning", check_demo_report_without_tuning),
]
