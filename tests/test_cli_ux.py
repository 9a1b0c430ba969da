"""Classes of CLI defect closed for every sub-command at once (issue 10, items 16 and 20).

Every parser is found by walking ``pamtune.cli.build_parser()``, so a command added later is
covered without editing this file.
"""
import argparse
import os
import subprocess
import sys

import pytest

from pamtune.cli import _all_parsers, build_parser, main
from pamtune.cli._common import output_actions


def _paths(parser, prefix=()):
    yield prefix, parser
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sp in a.choices.items():
                yield from _paths(sp, prefix + (name,))


ALL = [p for p, _ in _paths(build_parser()) if p]


def _required_argv(parser):
    """Dummy values for the required arguments of one parser (enough to parse)."""
    argv = []
    for a in parser._actions:
        if isinstance(a, (argparse._SubParsersAction, argparse._HelpAction)):
            continue
        if a.option_strings and not a.required:
            continue
        if not a.option_strings and a.nargs == "?":
            continue
        val = str(a.choices[0]) if a.choices else "1"
        n = 1 if a.nargs in (None, "+", "?") else (0 if a.nargs == 0 else a.nargs if isinstance(a.nargs, int) else 1)
        vals = [val] * n
        argv += ([a.option_strings[0]] if a.option_strings else []) + vals
    return argv


@pytest.mark.parametrize("path", ALL, ids=" ".join)
def test_help_and_mistyped_flag(path, capsys):
    """--help prints clean text (no RST) where every option has help; a mistyped flag exits 2 with
    one error line under the sub-command's own usage, and no traceback."""
    with pytest.raises(SystemExit) as e:
        main([*path, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: pamtune " + " ".join(path))
    for raw in ("``", "::", "%%", ":mod:", ":func:", ":class:"):
        assert raw not in out, f"raw RST {raw!r} in `pamtune {' '.join(path)} --help`"
    parser = dict(_paths(build_parser()))[path]
    for a in parser._actions:
        if not isinstance(a, argparse._SubParsersAction):
            assert a.help, f"`pamtune {' '.join(path)}` option {a.option_strings or a.dest} has no help"
    with pytest.raises(SystemExit) as e:
        main([*path, *_required_argv(parser), "--no-such-flag"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: pamtune " + " ".join(path)), err
    assert "unrecognized arguments: --no-such-flag" in err and "Traceback" not in err


OUTPUTS = [(path, a.option_strings[-1] if a.option_strings else None, a.dest, kind)
           for path, p in _paths(build_parser()) for a, kind in output_actions(p)]


def test_output_options_found():
    """The introspection finds the output options the issue names (so the next test is not empty)."""
    found = {(" ".join(p), o or d) for p, o, d, _ in OUTPUTS}
    for need in [("simulate", "--csv"), ("simulate", "--plot"), ("params write", "out"), ("design", "--out"),
                 ("fit static", "--out"), ("demo", "--out"), ("schedule", "--out"), ("tune", "--out")]:
        assert need in found, need


@pytest.mark.parametrize("path,opt,dest,kind", OUTPUTS, ids=lambda v: " ".join(v) if isinstance(v, tuple) else str(v))
def test_every_output_path_is_checked_before_work(path, opt, dest, kind, tmp_path, capsys):
    """Every output option of every command, pointed under a regular file (impossible for a file
    and a folder alike) or into a missing folder, exits 2 with one line naming the option."""
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    parser = dict(_paths(build_parser()))[path]
    bad = [str(blocker / "x.out")] + ([str(tmp_path / "missing" / "x.out")] if kind == "file" else [])
    for target in bad:
        argv = [a for a in _required_argv(parser)]
        if opt is None:  # a positional output: put the bad path in its place
            pos = [a for a in parser._actions if not a.option_strings and not isinstance(a, argparse._SubParsersAction)]
            argv = ["1" if a.dest != dest else target for a in pos]
        else:
            argv += [opt, target]
        rc = main([*path, *argv])
        err = capsys.readouterr().err
        assert rc == 2, (path, opt, target, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and (opt or dest.upper()) in lines[0] and target in lines[0], err
        assert "Traceback" not in err
    assert not (tmp_path / "missing").exists()


def _run(*args, **kw):
    return subprocess.run([sys.executable, "-m", "pamtune", *args], capture_output=True, text=True,
                          timeout=300, **kw)


def test_missing_folder_real_process(tmp_path):
    """As the issue reproduces it, in a real process: exit 2, one line, no file, no work done."""
    p = _run("simulate", "--csv", str(tmp_path / "nonexistent" / "x.csv"))
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.count("\n") == 1 and "--csv" in p.stderr and "does not exist" in p.stderr
    p = _run("params", "write", "thesis-arm", str(tmp_path / "nonexistent" / "x.toml"))
    assert p.returncode == 2 and "Traceback" not in p.stderr and "OUT" in p.stderr


@pytest.mark.parametrize("args", [("params", "show", "thesis-table1", "--reasons"), ("params", "list"),
                                  ("--help",), ("simulate", "--help"), ("params", "list", "--json")])
def test_broken_pipe_is_quiet(args):
    """`pamtune ... | head`: the reader is gone before the command writes (the read end is closed
    before the process starts, so every write fails with EPIPE): no traceback, exit 0 or 141."""
    r, w = os.pipe()
    os.close(r)
    try:
        p = subprocess.run([sys.executable, "-m", "pamtune", *args], stdout=w, stderr=subprocess.PIPE,
                           timeout=300)
    finally:
        os.close(w)
    err = p.stderr.decode()
    assert "Traceback" not in err and "BrokenPipe" not in err and "Exception ignored" not in err, err
    assert p.returncode in (0, 141), (p.returncode, err)


def test_every_parser_uses_the_clean_formatter():
    from pamtune.cli._common import CleanHelpFormatter
    assert all(p.formatter_class is CleanHelpFormatter for p in _all_parsers(build_parser()))


def test_schedule_runs_without_out(tmp_path):
    """The README's `pamtune schedule CONFIG --setpoints ...` works as written: --out has a default."""
    p = subprocess.run([sys.executable, "-m", "pamtune", "schedule", "thesis-table1", "--setpoints", "0.01,0.02",
                        "--budget", "4", "--batch", "4", "--no-joint", "--duration", "0.3"],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "reports" / "schedule" / "schedule.csv").is_file()


def test_readme_commands_parse():
    """Every `pamtune ...` command in the README's command table names flags the parser knows."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    cmds = re.findall(r"^\| `(pamtune [^`]+)`", readme, flags=re.M)
    assert len(cmds) >= 10
    parsers = dict(_paths(build_parser()))
    for cmd in cmds:
        for alt in cmd.split(" / "):
            words = alt.replace("[", " ").replace("]", " ").split()
            words = words[1:] if words[0] == "pamtune" else [cmd.split()[1], *words]
            path = tuple(w for w in words[:2] if w in {" ".join(p).split()[-1] for p in parsers if p})
            chain = [parsers[()]]
            for k in range(1, len(path) + 1):
                if path[:k] in parsers:
                    chain.append(parsers[path[:k]])
            known = {o for p in chain for a in p._actions for o in a.option_strings}
            for w in words:
                if w.startswith("--"):
                    assert w.split("=")[0] in known, f"README: `{alt}` uses {w}, unknown to `pamtune {' '.join(path)}`"


def test_pyproject_license_is_spdx():
    """`project.license` as a table makes setuptools print a 10-line deprecation warning per build
    (28 lines in `make demo`); an SPDX string needs setuptools >= 77 in the build environment."""
    import tomllib
    from pathlib import Path

    doc = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    assert isinstance(doc["project"]["license"], str)
    req = [r for r in doc["build-system"]["requires"] if r.startswith("setuptools")]
    assert req and int(req[0].split(">=")[1].split(".")[0]) >= 77


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_disk_full_is_one_line():
    """Writing an output on a full disk (/dev/full: every write fails with ENOSPC): one line, exit 1."""
    p = _run("params", "write", "thesis-table1", "/dev/full")
    assert p.returncode == 1 and "No space left on device" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr and p.stderr.count("\n") == 1
