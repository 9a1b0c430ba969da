"""Fit the static force models to the Festo DMSP-20-300 map and predict held-out pressures.

    .venv/bin/python examples/festo_fit/fit_festo.py [OUTDIR]

Writes one plot per model (measured vs model, force against length per pressure) and the
recommended model's parameters as TOML to OUTDIR (default: examples/festo_fit/out).
The same from the command line:

    pamtune fit static src/pamtune/data/festo_dmsp20_300_force_map.csv --model elastic \
        --train-pressures every-other --plot elastic.png --out elastic.toml
"""
from __future__ import annotations

import sys
from pathlib import Path

from pamtune.ident import static_fit as sf
from pamtune.models.force_models import available_models


def main(outdir: Path) -> None:
    outdir.mkdir(parents=True, exist_ok=True)
    data = sf.packaged_festo_map()  # Martens & Boblan 2017, table A1
    train = sf.parse_selection("every-other", data, "pressure")
    print(f"{'model':16s} {'train max %':>11s} {'held-out max %':>14s} {'held-out RMS %':>14s}")
    for name in available_models():
        fit = sf.fit_static(name, data, train)
        sf.plot_fit(fit.model, data, train, outdir / f"{name}.png")
        print(f"{name:16s} {fit.train['max_pct']:11.2f} {fit.test['max_pct']:14.2f} {fit.test['rms_pct']:14.2f}")
        if name == "elastic":
            sf.write_params_toml(fit, outdir / "elastic.toml", source="festo_dmsp20_300_force_map.csv")
    print(f"plots and elastic.toml in {outdir}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent / "out")
