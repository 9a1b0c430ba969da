"""Material catalogue for muscle design, with electromagnetic flags and MRI classes.

The data live in ``pamtune/data/materials.toml`` (braid, bladder and fitting materials). Each
material has mechanical properties and the flags ``conductive``, ``ferromagnetic`` and an
``mri_class`` in ASTM F2503 terms ("MR Safe", "MR Conditional", "MR Unsafe"). Thesis
chapter 2: in MRI zone IV no part may be conductive (eddy currents heat it and degrade the image)
or ferromagnetic (projectile hazard), so :func:`zone4_reasons` rejects both.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from ..errors import ConfigError

MRI_CLASSES = ("MR Safe", "MR Conditional", "MR Unsafe")
ROLES = ("braid", "bladder", "fitting")
_PATH = Path(__file__).resolve().parents[1] / "data" / "materials.toml"


@dataclass(frozen=True)
class Material:
    """One catalogue entry.

    Attributes
    ----------
    key, role : str
        Catalogue key (``"aramid"``) and role (``"braid"``, ``"bladder"``, ``"fitting"``).
    name : str
        Description.
    conductive, ferromagnetic : bool
        Electromagnetic flags.
    mri_class : str
        ASTM F2503 class.
    props : dict
        The other properties (SI units in the names: ``youngs_modulus_pa``, ``c10_pa``...).
    """

    key: str
    role: str
    name: str
    conductive: bool
    ferromagnetic: bool
    mri_class: str
    props: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, k: str) -> Any:
        return self.props[k]

    def to_dict(self) -> dict[str, Any]:
        return {"key": self.key, "role": self.role, "name": self.name, "conductive": self.conductive,
                "ferromagnetic": self.ferromagnetic, "mri_class": self.mri_class, **self.props}


@lru_cache(maxsize=1)
def catalogue() -> dict[str, dict[str, Material]]:
    """``{role: {key: Material}}`` read from the packaged TOML."""
    raw = tomllib.loads(_PATH.read_text())
    out: dict[str, dict[str, Material]] = {}
    for role in ROLES:
        out[role] = {}
        for key, d in raw.get(role, {}).items():
            d = dict(d)
            mc = d.pop("mri_class")
            if mc not in MRI_CLASSES:
                raise ConfigError(f"materials.{role}.{key}.mri_class", mc, ", ".join(MRI_CLASSES))
            out[role][key] = Material(key, role, d.pop("name"), bool(d.pop("conductive")),
                                      bool(d.pop("ferromagnetic")), mc, d)
    return out


def get_material(role: str, key: str) -> Material:
    """The material ``key`` of ``role``; ConfigError naming the choices otherwise."""
    cat = catalogue()
    if role not in cat:
        raise ConfigError("material role", role, ", ".join(ROLES))
    if key not in cat[role]:
        raise ConfigError(f"--{role}", key, ", ".join(cat[role]))
    return cat[role][key]


def zone4_reasons(m: Material) -> list[str]:
    """Why ``m`` may not be used in MRI zone IV (empty list: allowed)."""
    r = []
    if m.ferromagnetic:
        r.append("ferromagnetic (projectile hazard)")
    if m.conductive:
        r.append("electrically conductive (eddy-current heating, image artefacts)")
    if m.mri_class != "MR Safe" and not r:
        r.append(f"classified {m.mri_class}")
    return r
