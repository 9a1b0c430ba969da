"""The Zarr (v3) store of a sweep: layout, fingerprint, resume and per-chunk bookkeeping.

Layout of ``map.zarr`` (a Zarr v3 group)::

    /                      attrs["pamtune_sweep"]: objective, grid spec, config TOML, version, dt, ...
    /cost                  float64, shape = grid shape, chunks = chunk shape, dimension_names = axes
    /status                int8, simulator status per point (0 ok, 2 capped: cost is a lower bound, 3 diverged)
    /metrics/<name>        float64, secondary metrics (``--metrics``)
    /coords/<axis>         float64 1-D coordinate of each swept axis
    /chunks/done           uint8, one flag per chunk (shape = chunk grid, one object per flag)
    /chunks/count          int32, how many times the chunk was computed (over all runs)
    /chunks/computed_at    float64, Unix time the chunk's result was written
    /chunks/seconds        float64, compute time of the chunk on its worker
    /chunks/run            int32, index of the run (attrs runs[]) that wrote it
    /chunks/crc32          int64, CRC-32 of the chunk's stored data (cost, status, metrics; -1: none)

Every chunk of data is one object (file) in the store and zarr's LocalStore writes each object
through a temporary file and a rename, so a write is all-or-nothing. A chunk's data arrays are
written first, then its checksum, and its ``done`` flag last: a sweep killed at any moment leaves
only complete chunks flagged done, and resuming computes exactly the unflagged ones.

What a kill cannot do, a disk, a copy or a user can: a chunk file deleted or damaged under a done
flag. :meth:`SweepStore.verify` reads every done chunk back and compares it with the checksum
stored beside its flag; a resume (:func:`pamtune.sweep.run_sweep`) recomputes what is missing,
unreadable or altered and says so on stderr, and :func:`pamtune.sweep.open_map` refuses such a
store with a message naming the chunk and the repair (``pamtune sweep --repair --out STORE``).
Stores written before the checksum existed are still verified for readability and holes.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import shutil
import socket
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError, DataError
from ..params import ParameterSet
from .grid import Grid

__all__ = ["SweepStore", "fingerprint", "existing_chunk_shape", "FORMAT", "ChunkProblem", "chunk_checksum",
           "verify_store", "repair_hint"]

FORMAT = 1
ATTR = "pamtune_sweep"
#: The per-chunk checksum array (absent in stores written before it existed).
CRC = "chunks/crc32"


def chunk_checksum(arrays: "list[np.ndarray]") -> int:
    """CRC-32 over the bytes of a chunk's stored arrays, in order (cost float64, status int8,
    then each metric float64), as a non-negative int."""
    c = 0
    for a in arrays:
        c = zlib.crc32(memoryview(np.ascontiguousarray(a)).cast("B"), c)
    return int(c)


@dataclass(frozen=True)
class ChunkProblem:
    """A chunk flagged done whose stored data cannot be trusted.

    Attributes
    ----------
    index : tuple of int
        The chunk's index in the chunk grid.
    array : str
        The array at fault (``cost``, ``status``, ``metrics/t98``, ``chunks/done``, ...).
    kind : str
        ``"missing"`` (the object is gone: zarr would read it as NaN), ``"unreadable"`` (it does
        not decode) or ``"altered"`` (it decodes to other values than were written).
    detail : str
        The file and what was found.
    """

    index: tuple[int, ...]
    array: str
    kind: str
    detail: str

    def __str__(self) -> str:
        return f"chunk {tuple(self.index)} of '{self.array}' is {self.kind} ({self.detail})"


def repair_hint(path: str | os.PathLike) -> str:
    """The command that repairs the store at ``path``."""
    return (f"repair: `pamtune sweep --repair --out {path}` recomputes only the bad chunks "
            "(or re-run the sweep's own command)")


def _chunk_file(path: Path, array: str, index: tuple[int, ...]) -> Path:
    return path.joinpath(*array.split("/"), "c", *(str(int(i)) for i in index))


def fingerprint(config: Mapping[str, Any], grid: Grid, chunk_shape: tuple[int, ...]) -> dict[str, Any]:
    """The parts of a sweep that must match for a resume, and their hash."""
    parts = {"params": config["params"], "objective": config["objective"], "metrics": list(config["metrics"]),
             "cap": config["cap"], "seed": config.get("seed"), "grid": grid.to_dict(),
             "chunk_shape": list(chunk_shape)}
    if config.get("robust") is not None:
        parts["robust"] = config["robust"]
    h = {k: hashlib.sha256(json.dumps(v, sort_keys=True).encode()).hexdigest()[:16] for k, v in parts.items()}
    h["all"] = hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()
    return h


def _is_store(path: Path) -> bool:
    return (path / "zarr.json").is_file()


def _read_meta(path: Path) -> dict[str, Any] | None:
    import zarr
    if not _is_store(path):
        return None
    try:
        g = zarr.open_group(str(path), mode="r")
    except Exception:
        return None
    return dict(g.attrs.get(ATTR, {})) or None


def existing_chunk_shape(path: str | os.PathLike) -> tuple[int, ...] | None:
    """The chunk shape of an existing sweep store at ``path`` (None if there is none)."""
    meta = _read_meta(Path(path))
    return tuple(meta["chunk_shape"]) if meta and "chunk_shape" in meta else None


class SweepStore:
    """A sweep's Zarr group opened for writing chunks (use :meth:`open_or_create`)."""

    def __init__(self, path: Path, group: Any, meta: dict[str, Any]):
        self.path = path
        self.group = group
        self.meta = meta

    # ------------------------------------------------------------------ creation / resume
    @classmethod
    def open_or_create(cls, path: str | os.PathLike, params: ParameterSet, config: Mapping[str, Any], grid: Grid,
                       chunk_shape: tuple[int, ...], *, overwrite: bool = False) -> "SweepStore":
        """Open the store of this sweep to resume it, or create it.

        Raises
        ------
        ConfigError
            ``path`` holds a different sweep (another grid, config, objective, metrics, cap, seed or
            chunk shape) and ``overwrite`` is false, or ``path`` exists and is not a sweep store.
        """
        import zarr
        p = Path(path)
        fp = fingerprint(config, grid, chunk_shape)
        if p.exists():
            meta = _read_meta(p)
            if meta is None:
                if p.is_dir() and not any(p.iterdir()):
                    shutil.rmtree(p)
                else:
                    raise ConfigError("--out", str(p), "a new path or an existing pamtune sweep store "
                                                        "(this path exists and is not one; not touched)")
            elif meta.get("fingerprint", {}).get("all") == fp["all"]:
                g = zarr.open_group(str(p), mode="r+")
                if CRC not in g:   # a store from before the checksums: its new chunks get one
                    cg = tuple(meta["chunk_grid"])
                    g["chunks"].create_array("crc32", shape=cg, chunks=(1,) * len(cg), dtype="int64",
                                             fill_value=-1)
                return cls(p, g, meta)
            elif overwrite:
                shutil.rmtree(p)
            else:
                old = meta.get("fingerprint", {})
                diff = [k for k in fp if k != "all" and old.get(k) != fp[k]]
                raise ConfigError("--out", str(p), "a store of the same sweep to resume; it holds a sweep with a "
                                                    f"different {', '.join(diff) or 'format'} "
                                                    "(use --overwrite to replace it, or another --out)")
        return cls._create(p, params, config, grid, chunk_shape, fp)

    @classmethod
    def _create(cls, p: Path, params: ParameterSet, config: Mapping[str, Any], grid: Grid,
                chunk_shape: tuple[int, ...], fp: dict[str, Any]) -> "SweepStore":
        import zarr
        from .. import __version__
        tmp = p.with_name(p.name + f".creating-{os.getpid()}")
        if tmp.exists():
            shutil.rmtree(tmp)
        g = zarr.open_group(str(tmp), mode="w")
        dims = grid.names
        g.create_array("cost", shape=grid.shape, chunks=chunk_shape, dtype="float64", fill_value=np.nan,
                       dimension_names=dims)
        g.create_array("status", shape=grid.shape, chunks=chunk_shape, dtype="int8", fill_value=-1,
                       dimension_names=dims)
        mg = g.create_group("metrics")
        for m in config["metrics"]:
            mg.create_array(m, shape=grid.shape, chunks=chunk_shape, dtype="float64", fill_value=np.nan,
                            dimension_names=dims)
        cg = g.create_group("coords")
        for a in grid.axes:
            arr = cg.create_array(a.name, shape=(a.size,), chunks=(max(1, a.size),), dtype="float64",
                                  dimension_names=[a.name])
            arr[:] = a.array()
            arr.attrs["key"] = a.key
        kg = g.create_group("chunks")
        cgrid = grid.chunk_grid(chunk_shape)
        ones = (1,) * len(cgrid)
        kg.create_array("done", shape=cgrid, chunks=ones, dtype="uint8", fill_value=0)
        kg.create_array("count", shape=cgrid, chunks=ones, dtype="int32", fill_value=0)
        kg.create_array("computed_at", shape=cgrid, chunks=ones, dtype="float64", fill_value=np.nan)
        kg.create_array("seconds", shape=cgrid, chunks=ones, dtype="float64", fill_value=np.nan)
        kg.create_array("run", shape=cgrid, chunks=ones, dtype="int32", fill_value=-1)
        kg.create_array("crc32", shape=cgrid, chunks=ones, dtype="int64", fill_value=-1)
        dt = float(params["simulation.dt_s"])
        cap = config["cap"]
        meta = {
            "format": FORMAT,
            "objective": config["objective"],
            "metrics": list(config["metrics"]),
            "grid_spec": grid.spec,
            "grid": grid.to_dict(),
            "axes": dims,
            "constants": {a.name: a.values[0] for a in grid.constants},
            "shape": list(grid.shape),
            "chunk_shape": list(chunk_shape),
            "chunk_grid": list(cgrid),
            "config_toml": params.to_toml(),
            "sweep_config": dict(config),
            "unit": params.measurement_unit,
            "config_name": params.name,
            "config_source": params.source,
            "pamtune_version": __version__,
            "dt_s": dt,
            "duration_s": float(params["scenario.duration_s"]),
            "n_steps": int(round(params["scenario.duration_s"] / dt)),
            "cap": cap,
            "seed": config.get("seed"),
            "robust": config.get("robust"),
            "capped_note": ("cost holds exact values: no early stop" if cap is None else
                            f"early stop at {config['objective']} > {cap}: where status == 2 the cost is only a "
                            "lower bound (the integral when the instance was stopped, just above the cap)"),
            "status_codes": {"-1": "not computed", "0": "ok", "1": "stopped at crossing", "2": "capped (lower bound)",
                             "3": "diverged", "4": "muscle length left (0, L)"},
            "date_created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "fingerprint": fp,
            "runs": [],
        }
        g.attrs[ATTR] = meta
        if p.exists():  # a concurrent creator won; use theirs if it matches
            shutil.rmtree(tmp)
            m2 = _read_meta(p)
            if m2 is None or m2.get("fingerprint", {}).get("all") != fp["all"]:
                raise ConfigError("--out", str(p), "a path no other sweep is creating at the same time")
            return cls(p, zarr.open_group(str(p), mode="r+"), m2)
        os.replace(tmp, p)
        return cls(p, zarr.open_group(str(p), mode="r+"), meta)

    # ------------------------------------------------------------------ runs and chunks
    def _set_meta(self) -> None:
        self.group.attrs[ATTR] = self.meta

    def begin_run(self, mode: str) -> int:
        """Record the start of a run; returns its index in ``attrs.runs``."""
        runs = self.meta.setdefault("runs", [])
        runs.append({"started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                     "host": socket.gethostname(), "pid": os.getpid(), "mode": mode,
                     "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None})
        self._set_meta()
        return len(runs) - 1

    def end_run(self, run: int, *, chunks: int, wall_s: float) -> None:
        """Record the end of run ``run`` (not reached when the process is killed)."""
        self.meta["runs"][run].update({"finished": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                                       "chunks_computed": int(chunks), "wall_s": float(wall_s)})
        self._set_meta()

    def done(self) -> np.ndarray:
        """The per-chunk done mask (bool, shape = chunk grid); an unreadable flag counts as not done."""
        return _read_flags(self.group, "chunks/done", tuple(self.meta["chunk_grid"]), 0).astype(bool)

    def verify(self) -> list[ChunkProblem]:
        """Read every chunk flagged done back and check it (see :func:`verify_store`)."""
        return verify_store(self.path, self.group, self.meta)

    def forget(self, problems: "list[ChunkProblem]") -> list[tuple[int, ...]]:
        """Clear the done flags of the chunks in ``problems`` and delete their stored objects, so
        that they are computed again from scratch; returns their indices."""
        idxs = sorted({tuple(pr.index) for pr in problems})
        arrays = ["cost", "status"] + [f"metrics/{m}" for m in self.meta["metrics"]]
        for k in idxs:
            for a in arrays:
                try:
                    _chunk_file(self.path, a, k).unlink()
                except FileNotFoundError:
                    pass
            for a in ("chunks/done", CRC):
                try:   # a damaged flag object is replaced, not decoded
                    _chunk_file(self.path, a, k).unlink()
                except FileNotFoundError:
                    pass
        return idxs

    def write_chunk(self, index: tuple[int, ...], slices: tuple[slice, ...], data: np.ndarray,
                    info: Mapping[str, Any]) -> None:
        """Write one evaluated chunk (``data`` from :func:`evaluate_chunk`), then flag it done."""
        shape = tuple(s.stop - s.start for s in slices)
        if data.shape[1:] != shape or data.shape[0] != 2 + len(self.meta["metrics"]):
            want = (2 + len(self.meta["metrics"]),) + shape
            raise DataError(f"chunk {index}: result of shape {data.shape}, expected {want}")
        g = self.group
        stored = [np.ascontiguousarray(data[0], dtype=np.float64), np.ascontiguousarray(data[1]).astype(np.int8)]
        stored += [np.ascontiguousarray(data[2 + j], dtype=np.float64) for j in range(len(self.meta["metrics"]))]
        g["cost"][slices] = stored[0]
        g["status"][slices] = stored[1]
        for j, m in enumerate(self.meta["metrics"]):
            g[f"metrics/{m}"][slices] = stored[2 + j]
        k = tuple(index)
        if CRC in g:
            g[CRC][k] = chunk_checksum(stored)
        cnt = g["chunks/count"]
        cnt[k] = int(cnt[k]) + 1
        g["chunks/seconds"][k] = float(info.get("seconds", np.nan))
        g["chunks/computed_at"][k] = float(info.get("finished", time.time()))
        g["chunks/run"][k] = len(self.meta.get("runs", [])) - 1
        g["chunks/done"][k] = 1  # last: the chunk counts as done only once everything is written

    def optimum(self) -> dict[str, Any]:
        """The grid point of the lowest finite cost computed so far."""
        cost = np.asarray(self.group["cost"][...])
        return optimum_of(cost, {a: np.asarray(self.group[f"coords/{a}"][...]) for a in self.meta["axes"]})


def optimum_of(cost: np.ndarray, coords: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """``{"cost": c, axis: value, ..., "index": [...]}`` at the lowest finite cost (empty if none)."""
    fin = np.isfinite(cost)
    if not fin.any():
        return {}
    i = int(np.argmin(np.where(fin, cost, np.inf)))
    idx = np.unravel_index(i, cost.shape)
    out: dict[str, Any] = {"cost": float(cost[idx]), "index": [int(j) for j in idx]}
    for (name, c), j in zip(coords.items(), idx):
        out[name] = float(c[j])
    return out


def _read_flags(group: Any, name: str, cgrid: tuple[int, ...], fill: int,
                bad: "list[tuple[tuple[int, ...], str]] | None" = None) -> np.ndarray:
    """A per-chunk bookkeeping array; objects that do not decode read as ``fill`` (and are listed
    in ``bad`` when given)."""
    try:
        return np.asarray(group[name][...])
    except Exception:
        arr = group[name]
        out = np.full(cgrid, fill, dtype=arr.dtype)
        for k in np.ndindex(*cgrid):
            try:
                out[k] = arr[k]
            except Exception as exc:
                if bad is not None:
                    bad.append((k, _short(exc)))
        return out


def _short(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[-1] if text else ''}"[:200]


def _chunk_slices(meta: Mapping[str, Any], k: tuple[int, ...]) -> tuple[slice, ...]:
    return tuple(slice(i * c, min((i + 1) * c, n)) for i, c, n in zip(k, meta["chunk_shape"], meta["shape"]))


def _read_array(path: Path, group: Any, name: str, meta: Mapping[str, Any], chunks: list[tuple[int, ...]],
                problems: "list[ChunkProblem]", fill: Any) -> np.ndarray:
    """The whole array, reading chunk by chunk only when a whole read fails (then each chunk that
    does not decode is reported and reads as ``fill``)."""
    arr = group[name]
    try:
        return np.asarray(arr[...])
    except Exception:
        pass
    out = np.full(tuple(meta["shape"]), fill, dtype=arr.dtype)
    for k in np.ndindex(*meta["chunk_grid"]):
        sl = _chunk_slices(meta, k)
        try:
            out[sl] = arr[sl]
        except Exception as exc:
            if k in chunks:
                problems.append(ChunkProblem(k, name, "unreadable", f"{_chunk_file(path, name, k)}: {_short(exc)}"))
    return out


def verify_store(path: str | os.PathLike, group: Any = None, meta: Mapping[str, Any] | None = None,
                 *, data: dict[str, np.ndarray] | None = None) -> list[ChunkProblem]:
    """Check every chunk flagged done: its objects exist, decode, hold no unset point, and match the
    CRC-32 stored beside its flag.

    Parameters
    ----------
    path : str or PathLike
        The sweep store.
    group, meta : optional
        The opened Zarr group and its pamtune metadata (opened read-only from ``path`` if absent).
    data : dict, optional
        Filled with the arrays read (``cost``, ``status``, ``metrics/<m>``, ``done``), so that a
        caller that needs them (:func:`pamtune.sweep.open_map`) reads the store only once.

    Returns
    -------
    list of ChunkProblem
        Empty when every done chunk is intact. Costs one read of the store (cheap next to
        computing it: a 10^6-point map is about 10 MB).
    """
    import zarr
    p = Path(path)
    if group is None:
        group = zarr.open_group(str(p), mode="r")
    if meta is None:
        meta = dict(group.attrs.get(ATTR, {}))
    cgrid = tuple(meta["chunk_grid"])
    problems: list[ChunkProblem] = []
    bad_flags: list[tuple[tuple[int, ...], str]] = []
    done = _read_flags(group, "chunks/done", cgrid, 0, bad_flags).astype(bool)
    for k, why in bad_flags:
        problems.append(ChunkProblem(k, "chunks/done", "unreadable", f"{_chunk_file(p, 'chunks/done', k)}: {why}"))
    chunks = [tuple(int(i) for i in k) for k in zip(*np.nonzero(done))]
    names = ["cost", "status"] + [f"metrics/{m}" for m in meta.get("metrics", [])]
    fills = {"status": -1}
    arrays = {n: _read_array(p, group, n, meta, chunks, problems, fills.get(n, np.nan)) for n in names}
    has_crc = CRC in group
    crc = _read_flags(group, CRC, cgrid, -1) if has_crc else np.full(cgrid, -1, np.int64)
    unreadable = {(pr.index, pr.array) for pr in problems}
    for k in chunks:
        sl = _chunk_slices(meta, k)
        if any((k, n) in unreadable for n in names):
            continue
        st = arrays["status"][sl]
        if (st < 0).any():
            gone = [n for n in names if not _chunk_file(p, n, k).is_file()]
            where = gone[0] if gone else "status"
            detail = (f"{_chunk_file(p, where, k)} does not exist" if gone else
                      f"{int((st < 0).sum())} of {st.size} points never written")
            problems.append(ChunkProblem(k, where, "missing", detail))
            continue
        want = int(crc[k])
        # zarr leaves out objects that hold only the fill value (an all-NaN metric), so a missing
        # file is damage only when the checksum (or, in older stores, an ok status) says so
        gone = [n for n in names if not _chunk_file(p, n, k).is_file()]
        if want >= 0:
            got = chunk_checksum([arrays[n][sl] for n in names])
            if got != want:
                if gone:
                    problems.append(ChunkProblem(k, gone[0], "missing", f"{_chunk_file(p, gone[0], k)} does not "
                                                                        "exist"))
                else:
                    problems.append(ChunkProblem(k, ",".join(names), "altered",
                                                 f"CRC-32 of the data read back {got:08x}, stored {want:08x}"))
        elif "cost" in gone and (st == 0).any():
            problems.append(ChunkProblem(k, "cost", "missing", f"{_chunk_file(p, 'cost', k)} does not exist"))
    if data is not None:
        data.update(arrays)
        data["done"] = done
    problems.sort(key=lambda pr: pr.index)
    return problems
