"""Accuracy of the static force models on the Festo DMSP-20-300 map (Martens & Boblan 2017).

Each model is fitted on a subset of the map (by pressure or length) and scored on the rest.
Errors are max and RMS of the clamped residual as % of the largest measured force (1653.5 N),
over all rows of the set (slack rows count only where the model predicts a pull).

    .venv/bin/python benchmarks/bench_static_fit.py            # Markdown table
    .venv/bin/python benchmarks/bench_static_fit.py --json     # one JSON object
"""
from __future__ import annotations

import argparse
import json
import time

from pamtune.ident import static_fit as sf
from pamtune.models.force_models import available_models

SPLITS = [
    ("all pressures (no hold-out)", "pressure", None),
    ("every other pressure (0,2,4..) -> rest", "pressure", "every-other"),
    ("every other pressure (1,3,5..) -> rest", "pressure", "every-other:1"),
    ("low <= 3.75 bar -> 4.5..6.75 bar", "pressure", "0..3.75bar"),
    ("high >= 2.5 bar -> 0.35..2.33 bar", "pressure", "2.5bar..6.75bar"),
    ("lengths >= 0.25 m -> 0.237, 0.222 m", "length", "0.25m..0.3m"),
]


def run(starts: int = 8) -> list[dict]:
    data = sf.packaged_festo_map()
    rows = []
    for model in available_models():
        for label, by, sel in SPLITS:
            train = None if sel is None else sf.parse_selection(sel, data, by)
            t0 = time.perf_counter()
            fit = sf.fit_static(model, data, train, n_starts=starts)
            rows.append({
                "model": model, "split": label, "selection": sel,
                "train_max_pct": fit.train["max_pct"], "train_rms_pct": fit.train["rms_pct"],
                "test_max_pct": fit.test.get("max_pct"), "test_rms_pct": fit.test.get("rms_pct"),
                "n_train": fit.train["n"], "n_test": fit.test.get("n", 0),
                "seconds": time.perf_counter() - t0, "params": fit.model.params,
            })
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--starts", type=int, default=8)
    args = ap.parse_args()
    rows = run(args.starts)
    if args.json:
        print(json.dumps({"max_force_n": sf.packaged_festo_map().max_force_n, "rows": rows}, indent=2))
        return
    f = lambda v: "–" if v is None else f"{v:.2f}"  # noqa: E731
    print("| model | train set -> held-out set | train max % | train RMS % | held-out max % | held-out RMS % | fit s |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['model']} | {r['split']} | {f(r['train_max_pct'])} | {f(r['train_rms_pct'])} | "
              f"{f(r['test_max_pct'])} | {f(r['test_rms_pct'])} | {r['seconds']:.2f} |")


if __name__ == "__main__":
    main()
