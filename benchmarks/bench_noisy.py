"""Noisy benchmark of thesis Tables 4-5 (J1, J2): thin wrapper of ``pamtune benchmark noisy``.

Usage::

    .venv/bin/python benchmarks/bench_noisy.py --seeds 20 --budgets 100,500 --workers 2 --out reports/bench_noisy

All options are those of ``pamtune benchmark noisy --help``; the work is done by
:mod:`pamtune.optim.benchmark`.
"""
from __future__ import annotations

import sys

from pamtune.cli import main

if __name__ == "__main__":
    sys.exit(main(["benchmark", "noisy", *sys.argv[1:]]))
