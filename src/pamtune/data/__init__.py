"""Data shipped with pamtune: named parameter sets (``params/*.toml``) and reference data."""
