"""Chunk evaluation and the sweep driver (in-process, Dask scheduler, dask-jobqueue cluster).

The unit of work is a *chunk*: a rectangular block of the grid, simulated as one
:func:`pamtune.simulate_batch` call (the numba backend spreads one batch over all local cores
with threads, so one big batch per chunk is the efficient in-process path). The same plain
function, :func:`evaluate_chunk`, runs in-process or on Dask workers, which import it from
pamtune; only the client writes to the Zarr store (:mod:`pamtune.sweep.store`), one chunk at a
time, so workers need no shared file system.
"""
from __future__ import annotations

import math
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..errors import ConfigError
from ..params import ParameterSet
from .grid import Grid, parse_grid

__all__ = ["evaluate_chunk", "evaluate_chunk_timed", "sweep_config", "params_from_config",
           "default_chunk", "run_sweep", "probe_scheduler", "SweepSummary", "SweepSettings", "settings_from_params", "settings_from_store",
           "OBJECTIVE_ROWS"]

#: Rows of :func:`evaluate_chunk`'s output before the secondary metrics: the objective, then the
#: simulator's status code.
OBJECTIVE_ROWS = ("cost", "status")

#: Default target work per chunk in instance-steps (about 10-30 s on one core today; far above
#: the ~2.5 ms a Dask task costs, far below the time one would mind losing to a kill).
TARGET_CHUNK_WORK = 2.0e8


def sweep_config(params: ParameterSet, objective: str, *, metrics: Sequence[str] = (), cap: float | None = None,
                 backend: str | None = None, threads: int | None = None, seed: int | None = None,
                 robust: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The JSON-able description of a sweep that :func:`evaluate_chunk` receives.

    Parameters
    ----------
    params : ParameterSet
        The system (batch-wide fields, defaults of the per-instance ones).
    objective : str
        A name from :func:`pamtune.objectives.available`.
    metrics : sequence of str
        Secondary metrics to keep (objective names or :attr:`pamtune.BatchResult.metrics` keys).
    cap : float, optional
        Per-instance early stop of an integral objective (the value is then a lower bound).
    backend, threads, seed
        As in :func:`pamtune.simulate_batch`; ``threads=None`` uses all cores in-process and the
        worker's thread count on a Dask worker.
    robust : mapping, optional
        A ``[robust]`` table (:func:`pamtune.sweep.robust.robust_spec`): every grid point is
        simulated on ``samples`` Monte Carlo plant samples (extra batch instances, the same samples
        for every point) and its objective and metrics are reduced (mean, max = worst case, qNN).
    """
    from .. import objectives as _obj
    if not isinstance(objective, str) or objective not in _obj.available():
        raise ConfigError("--objective", objective, "one of " + ", ".join(_obj.available()))
    metrics = [m for m in metrics if m]
    allowed_metrics = set(_obj.available()) | _metric_names()
    for m in metrics:
        if m not in allowed_metrics:
            raise ConfigError("--metrics", m, "objective or metric names: " + ", ".join(sorted(allowed_metrics)))
    if len(set(metrics)) != len(metrics):
        raise ConfigError("--metrics", ",".join(metrics), "each metric once")
    if cap is not None:
        if not (isinstance(cap, (int, float)) and math.isfinite(cap) and cap > 0):
            raise ConfigError("--cap", cap, "a finite number > 0")
        if _obj.get(objective).cap_metric is None:
            raise ConfigError("--cap", cap, "a cap only with an integral objective (iae, itae, ise)")
    cfg = {"params": params.to_dict(), "name": params.name, "objective": objective, "metrics": list(metrics),
           "cap": None if cap is None else float(cap), "backend": backend,
           "threads": None if threads is None else int(threads), "seed": seed}
    if robust is not None:
        from .robust import robust_spec
        if cap is not None:
            raise ConfigError("--cap", cap, "no cap with a robust objective (a reduced lower bound means nothing)")
        cfg["robust"] = robust_spec(robust)
    return cfg


def _metric_names() -> set[str]:
    from ..sim import kernel as K
    return set(K.OUT_FIELDS) | {"direct", "rise_time", "overshoot_pct"}


def params_from_config(config: Mapping[str, Any]) -> ParameterSet:
    """Rebuild the :class:`ParameterSet` of a :func:`sweep_config` dictionary."""
    flat = {f"{s}.{k}": v for s, tab in config["params"].items() for k, v in tab.items()}
    return ParameterSet(flat, name=str(config.get("name", "sweep")))


def _worker_threads() -> int | None:
    try:
        from distributed import get_worker
        return int(get_worker().state.nthreads)
    except Exception:
        return None


def evaluate_chunk(config: Mapping[str, Any], chunk_spec: Mapping[str, Any]) -> np.ndarray:
    """Simulate one chunk of a sweep grid.

    A plain, importable function: Dask workers run it as ``evaluate_chunk(config, chunk_spec)``.

    Parameters
    ----------
    config : mapping
        From :func:`sweep_config`.
    chunk_spec : mapping
        From :meth:`pamtune.sweep.grid.Grid.chunk_spec`: the axis values of the chunk, the axis
        order and the constants.

    Returns
    -------
    ndarray
        ``(2 + n_metrics, *chunk_shape)`` float64: the objective, the status code (0 ok, 2
        capped: the objective is then a lower bound, 3 diverged, ...), then each secondary
        metric.
    """
    from ..sim import simulate_batch
    params = params_from_config(config)
    order = list(chunk_spec["axis_order"])
    axes = [np.asarray(chunk_spec["axes"][k], dtype=float) for k in order]
    shape = tuple(a.size for a in axes)
    mesh = np.meshgrid(*axes, indexing="ij") if axes else []
    inputs: dict[str, Any] = {k: float(v) for k, v in chunk_spec.get("constants", {}).items()}
    for k, m in zip(order, mesh):
        inputs[k] = m.ravel()
    initial_y = inputs.pop("initial_y", None)
    n = int(np.prod(shape, dtype=np.int64)) if shape else 1
    threads = config.get("threads")
    if threads is None:
        threads = _worker_threads()
    seed = config.get("seed")
    if seed is not None:  # one noise stream per chunk, a pure function of (seed, chunk index)
        seed = int(np.random.SeedSequence([int(seed)] + [int(i) for i in chunk_spec["index"]])
                   .generate_state(1)[0] >> 1)
    rob = config.get("robust")
    if rob is not None:
        from .robust import robust_batch
        rseed = rob["seed"]
        if rseed is not None:  # plant samples common to every chunk; noise streams per chunk
            noise_seed = int(np.random.SeedSequence([int(rseed)] + [int(i) for i in chunk_spec["index"]])
                             .generate_state(1)[0] >> 1)
        r, _, st, mv = robust_batch(params, n, inputs, samples=rob["samples"], uncertainty=rob["uncertainty"],
                                    reduce=rob["reduce"], objective=config["objective"], seed=rseed,
                                    noise_std=rob["noise_std"], metrics=tuple(config.get("metrics", [])),
                                    initial_y=initial_y, backend=config.get("backend"), threads=threads,
                                    **({} if rseed is None else {"noise_seed": noise_seed}))
        rows = [r, st.astype(float)] + [mv[m] for m in config.get("metrics", [])]
        return np.stack([np.broadcast_to(v, (n,)) for v in rows]).reshape((len(rows),) + shape)
    res = simulate_batch(params, objective=config["objective"], cap=config.get("cap"), backend=config.get("backend"),
                         threads=threads, seed=seed, initial_y=initial_y, n=n, inputs=inputs)
    rows = [res.cost, res.status.astype(float)]
    for m in config.get("metrics", []):
        rows.append(np.asarray(res.metrics[m], dtype=float) if m in res.metrics else np.asarray(res.evaluate(m), float))
    return np.stack([np.broadcast_to(r, (n,)) for r in rows]).reshape((len(rows),) + shape)


def evaluate_chunk_timed(config: Mapping[str, Any], chunk_spec: Mapping[str, Any]) -> tuple[np.ndarray, dict[str, Any]]:
    """:func:`evaluate_chunk` plus where and how long it ran (``seconds``, ``host``, ``pid``)."""
    t0 = time.perf_counter()
    out = evaluate_chunk(config, chunk_spec)
    return out, {"seconds": time.perf_counter() - t0, "host": socket.gethostname(), "pid": os.getpid(),
                 "finished": time.time()}


#: Interval of the progress lines of ``progress="log"`` [s].
LOG_EVERY_S = 30.0
#: Time per chunk that is not simulation (packing, objective, store write, scheduling) [s]; the
#: chunking weighs it against the tail of idle slots at the end of a sweep.
CHUNK_OVERHEAD_S = 0.02
#: Instance-steps per second of one core used to convert :data:`CHUNK_OVERHEAD_S` into lanes.
_STEPS_PER_S = 2.0e7


def _padded(n: int) -> int:
    """Lanes the kernel runs for a single-threaded batch of ``n`` instances (whole blocks of 64, or
    of 8 below 64: see :func:`pamtune.sim.backends.run_numba`)."""
    w = 64 if n >= 64 else 8
    return -(-n // w) * w


def _chunking_cost(grid: Grid, chunk: int, slots: int, n_steps: int) -> tuple[float, int]:
    """Estimated wall time of a sweep chunked at ``chunk`` points, in lanes of one slot: lanes run
    (with the padding of each chunk's last block) / slots, plus the tail (about half a chunk idle
    per slot at the end) and the per-chunk overhead. Returns (cost, number of chunks)."""
    import itertools
    cs = grid.chunk_shape(chunk)
    per_axis = []
    for n, c in zip(grid.shape, cs):
        full, rest = divmod(n, c)
        per_axis.append([(c, full)] + ([(rest, 1)] if rest else []))
    lanes, n_chunks = 0, 0
    for combo in itertools.product(*per_axis):
        size = int(np.prod([c for c, _ in combo]))
        count = int(np.prod([k for _, k in combo]))
        lanes += count * _padded(size)
        n_chunks += count
    overhead_lanes = CHUNK_OVERHEAD_S * _STEPS_PER_S / max(1, n_steps)
    cost = lanes / slots * (1.0 + 0.5 * slots / n_chunks) + n_chunks * overhead_lanes / slots
    return cost, n_chunks


def default_chunk(params: ParameterSet, grid: Grid, workers: int | None = None) -> int:
    """Grid points per chunk, from the grid's shape and the number of slots that compute chunks.

    Of the chunk sizes of at most about :data:`TARGET_CHUNK_WORK` instance-steps (what one would
    mind losing to a kill), the one with the lowest estimated wall time: the lanes the kernel runs
    (a chunk of 200 points runs 256 lanes, one of 500 runs 512) spread over the slots, plus the
    idle tail at the end (chunks are handed to slots as they free up: more, smaller chunks leave
    less) and :data:`CHUNK_OVERHEAD_S` per chunk.

    Parameters
    ----------
    params : ParameterSet
        The system (its duration and step give the steps per simulation).
    grid : Grid
        The sweep grid.
    workers : int, optional
        Slots computing chunks at the same time: Dask worker processes, or in-process the cores
        (default: :func:`pamtune.sim.backends.default_threads`).
    """
    if workers is None:
        from ..sim.backends import default_threads
        workers = default_threads()
    slots = max(1, int(workers))
    n_steps = max(1, int(round(params["scenario.duration_s"] / params["simulation.dt_s"])))
    c_max = max(64, int(TARGET_CHUNK_WORK // n_steps) // 64 * 64)
    shape = grid.shape
    cands = set()
    for d in range(len(shape)):             # every count that gives a distinct rectangular chunk
        trail = int(np.prod(shape[d + 1:], dtype=np.int64))
        if trail > c_max:
            continue
        for k in range(1, shape[d] + 1):
            if k * trail > c_max:
                break
            cands.add(k * trail)
    cands.update(range(64, min(c_max, grid.size) + 1, 64))
    cands = {c for c in cands if c <= grid.size} or {grid.size}
    best = min(sorted(cands, reverse=True), key=lambda c: _chunking_cost(grid, c, slots, n_steps)[0])
    return int(best)


@dataclass
class SweepSettings:
    """What a sweep needs besides the parameter set (the CLI and ``[sweep]`` merge into this)."""

    grid: Grid
    objective: str = "iae"
    metrics: list[str] = field(default_factory=list)
    cap: float | None = None
    chunk: int | None = None
    scheduler: str | None = None
    workers: int | None = None
    threads: int | None = None
    backend: str | None = None
    seed: int | None = None
    cluster: dict[str, Any] | None = None
    robust: dict[str, Any] | None = None


def settings_from_params(params: ParameterSet, *, grid: str | None = None, objective: str | None = None,
                         metrics: str | Sequence[str] | None = None, cap: float | None = None,
                         chunk: int | None = None, scheduler: str | None = None, workers: int | None = None,
                         threads: int | None = None, backend: str | None = None, seed: int | None = None,
                         force: bool = False, robust: bool | None = None) -> SweepSettings:
    """Merge a config's ``[sweep]`` table (``params.extra["sweep"]``) with explicit overrides.

    ``[sweep]`` keys: ``grid`` (a string or a table ``{kp = "0:1000:1", kd = 1}``), ``objective``,
    ``metrics`` (list or comma string), ``cap``, ``chunk``, ``scheduler``, ``workers``,
    ``threads``, ``backend``, ``seed``, ``force``, ``robust`` (true: use the config's ``[robust]``
    table, see :mod:`pamtune.sweep.robust`), and a ``[sweep.cluster]`` table. ``robust=True``
    here does the same.
    """
    tab = dict(params.extra.get("sweep", {}) or {})
    known = {"grid", "objective", "metrics", "cap", "chunk", "scheduler", "workers", "threads", "backend", "seed",
             "force", "cluster", "robust"}
    for k in tab:
        if k not in known:
            raise ConfigError(f"sweep.{k}", tab[k], "keys of [sweep]: " + ", ".join(sorted(known)), params.source)
    g = grid if grid is not None else tab.get("grid")
    if g is None:
        raise ConfigError("--grid", None, "a grid (--grid kp=0:1000:1,ki=0:1000:1,kd=1 or [sweep] grid = ...)")
    m = metrics if metrics is not None else tab.get("metrics", [])
    if isinstance(m, str):
        m = [s.strip() for s in m.split(",") if s.strip()]
    cluster = tab.get("cluster")
    if cluster is not None and not isinstance(cluster, Mapping):
        raise ConfigError("sweep.cluster", cluster, "a table [sweep.cluster] kind = \"slurm\" cores = ... memory = ...")

    def pick(v, key):
        return v if v is not None else tab.get(key)

    rob = None
    if robust if robust is not None else bool(tab.get("robust", False)):
        rt = params.extra.get("robust")
        if not rt:
            raise ConfigError("--robust", True, "a [robust] table in the config (samples, reduce, "
                                                "[robust.uncertainty])", params.source)
        from .robust import robust_spec
        rob = robust_spec(rt)
    grid_obj = parse_grid(g, force=bool(force or tab.get("force", False)))
    if not grid_obj.axes:
        raise ConfigError("--grid", grid_obj.spec, "at least one swept axis (lo:hi:step or a list of 2+ values)")
    s = SweepSettings(grid=grid_obj, objective=pick(objective, "objective") or "iae", metrics=list(m),
                      cap=pick(cap, "cap"), chunk=pick(chunk, "chunk"), scheduler=pick(scheduler, "scheduler"),
                      workers=pick(workers, "workers"), threads=pick(threads, "threads"),
                      backend=pick(backend, "backend"), seed=pick(seed, "seed"),
                      cluster=dict(cluster) if cluster is not None else None, robust=rob)
    for name in ("chunk", "workers", "threads"):
        v = getattr(s, name)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise ConfigError(f"--{name}", v, "an integer >= 1")
    return s


def settings_from_store(path: str | os.PathLike) -> tuple[ParameterSet, SweepSettings]:
    """The parameter set and settings of the sweep recorded in the store at ``path``, so that it
    can be resumed or repaired without its original command (``pamtune sweep --repair --out PATH``).

    Raises
    ------
    ConfigError
        ``path`` is not a pamtune sweep store, or one too old to record its sweep (then re-run
        the original command on it).
    """
    from pathlib import Path as _P

    from .store import ATTR
    p = _P(path)
    try:
        import zarr
        meta = dict(zarr.open_group(str(p), mode="r").attrs.get(ATTR, {})) if (p / "zarr.json").is_file() else {}
    except Exception:
        meta = {}
    if not meta:
        raise ConfigError("--out", str(p), "an existing pamtune sweep store to repair (this path holds none)")
    cfg = meta.get("sweep_config")
    if cfg is None:
        raise ConfigError("--repair", str(p), "a store that records its sweep (this one is older): re-run the "
                                                "sweep's own command on it, which verifies and repairs it too")
    params = params_from_config(cfg)
    grid = parse_grid(meta["grid_spec"], force=True)
    st = SweepSettings(grid=grid, objective=cfg["objective"], metrics=list(cfg.get("metrics", [])),
                       cap=cfg.get("cap"), backend=cfg.get("backend"), threads=cfg.get("threads"),
                       seed=cfg.get("seed"), robust=cfg.get("robust"))
    return params, st


@dataclass
class SweepSummary:
    """What a call of :func:`run_sweep` did."""

    out: str
    shape: tuple[int, ...]
    chunk_shape: tuple[int, ...]
    n_chunks: int
    chunks_before: int
    chunks_computed: int
    simulations: int
    wall_s: float
    compute_s: float
    mode: str
    workers: int | None
    optimum: dict[str, Any]
    resumed: bool
    repaired: list[list[int]] = field(default_factory=list)
    setup_s: float = 0.0

    @property
    def sims_per_s(self) -> float:
        return self.simulations / self.wall_s if self.wall_s > 0 else float("nan")

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["sims_per_s"] = self.sims_per_s
        d["overhead_per_chunk_s"] = self.overhead_per_chunk_s
        return d

    @property
    def overhead_per_chunk_s(self) -> float:
        """``(wall * slots - sum of chunk compute times) / chunks``: time per chunk not spent
        simulating (scheduling, transfers, writes, idle slots at the end)."""
        if not self.chunks_computed:
            return float("nan")
        slots = 1 if self.mode == "in-process" else max(1, self.workers or 1)
        return (self.wall_s * slots - self.compute_s) / self.chunks_computed


def _make_cluster(cluster: Mapping[str, Any], workers: int | None):
    """A Dask cluster object from a ``[sweep.cluster]`` table."""
    spec = dict(cluster)
    kind = str(spec.pop("kind", "")).lower()
    jobs = spec.pop("jobs", None)
    if kind == "local":
        from distributed import LocalCluster
        n = int(jobs or workers or os.cpu_count() or 1)
        return LocalCluster(n_workers=n, threads_per_worker=int(spec.pop("threads_per_worker", 1)), processes=True,
                            **spec), None
    classes = {"slurm": "SLURMCluster", "pbs": "PBSCluster", "sge": "SGECluster", "lsf": "LSFCluster",
               "htcondor": "HTCondorCluster", "oar": "OARCluster", "moab": "MoabCluster"}
    if kind not in classes:
        raise ConfigError("sweep.cluster.kind", kind or None, "one of local, " + ", ".join(classes))
    try:
        import dask_jobqueue  # noqa: F401
    except ImportError:
        raise ConfigError("sweep.cluster.kind", kind,
                          "a cluster kind whose library is installed: dask-jobqueue is not "
                          "(pip install dask-jobqueue), or use --scheduler tcp://HOST:PORT") from None
    cls = getattr(dask_jobqueue, classes[kind])
    c = cls(**spec)
    return c, int(jobs or 1)


def run_sweep(params: ParameterSet, settings: SweepSettings, out: str, *, overwrite: bool = False,
              progress: bool | str = True, on_chunk: Callable[[tuple[int, ...]], None] | None = None,
              max_chunks: int | None = None, verify: bool = True,
              say: Callable[[str], None] | None = None) -> SweepSummary:
    """Run (or resume) a sweep into the Zarr store ``out``.

    Parameters
    ----------
    params : ParameterSet
        The system.
    settings : SweepSettings
        Grid, objective, chunking and where to run (see :func:`settings_from_params`).
    out : str
        Directory of the Zarr store. An existing store of the same sweep is resumed: only chunks
        whose ``done`` flag is unset are computed.
    overwrite : bool
        Replace an existing store of a different sweep instead of raising.
    progress : bool or {"bar", "log"}
        True or ``"bar"``: a tqdm bar on stderr (chunks, simulations per second, time left);
        ``"log"``: a line through ``say`` about every :data:`LOG_EVERY_S` seconds with the same
        figures (for logs and batch jobs without a terminal); False: nothing.
    on_chunk : callable, optional
        Called with each chunk index after it was written (tests, monitoring).
    max_chunks : int, optional
        Stop after computing this many chunks (the store stays resumable).
    verify : bool
        On resume, read every chunk flagged done back and check it against its stored CRC-32
        (:meth:`pamtune.sweep.store.SweepStore.verify`); chunks that are missing, unreadable or
        altered are deleted and computed again, each named through ``say``. One read of the store.
    say : callable, optional
        Where messages go (default: one line each on stderr).

    Returns
    -------
    SweepSummary
    """
    from . import store as S

    if say is None:
        def say(msg: str) -> None:
            print(msg, file=sys.stderr, flush=True)
    grid = settings.grid
    config = sweep_config(params, settings.objective, metrics=settings.metrics, cap=settings.cap,
                          backend=settings.backend, threads=settings.threads, seed=settings.seed,
                          robust=settings.robust)
    if isinstance(settings.scheduler, str) and settings.scheduler != "local":
        probe_scheduler(settings.scheduler)   # fail fast, before a store is created
    existing = S.existing_chunk_shape(out)
    if settings.chunk is None and existing is not None and not overwrite and len(existing) == len(grid.shape):
        chunk_shape = existing
    else:
        on_dask = bool(settings.scheduler or settings.cluster)
        slots = settings.workers if on_dask else settings.threads
        chunk = settings.chunk or default_chunk(params, grid, slots or (1 if on_dask else None))
        chunk_shape = grid.chunk_shape(int(chunk))
    st = S.SweepStore.open_or_create(out, params, config, grid, chunk_shape, overwrite=overwrite)
    done = st.done()
    repaired: list[tuple[int, ...]] = []
    if verify and done.any():
        problems = st.verify()
        if problems:
            for pr in problems:
                say(f"sweep: {pr}: recomputing it")
            repaired = st.forget(problems)
            done = st.done()
            say(f"sweep: {len(repaired)} damaged chunk(s) of {out} cleared; they are computed again now")
    todo = [(idx, sl) for idx, sl in grid.chunks(chunk_shape) if not done[idx]]
    if max_chunks is not None:
        todo = todo[:max_chunks]
    n_chunks = int(np.prod(grid.chunk_grid(chunk_shape)))
    before = int(done.sum())
    n_sims = sum(int(np.prod([s.stop - s.start for s in sl])) for _, sl in todo)
    from tqdm.auto import tqdm
    log_lines = progress == "log"
    bar = tqdm(total=n_sims, unit="sim", unit_scale=True, desc="sweep", disable=progress in (False, None, "log"),
               smoothing=0.1,
               dynamic_ncols=True)
    bar.set_postfix_str(f"chunks {before}/{n_chunks}")
    if log_lines:
        say(f"sweep: {len(todo)} of {n_chunks} chunks to compute ({n_sims} simulations; {before} done before)")
    finished = before
    compute_s = 0.0
    if todo and not (settings.scheduler or settings.cluster):
        _warm_kernel(config)
    t0 = time.perf_counter()
    t_chunks = [t0]        # when the first chunk was handed out (after a cluster's start-up)
    done_sims, last_log = [0], [t0]
    run_id = st.begin_run(mode="dask" if (settings.scheduler or settings.cluster) else "in-process")

    def commit(idx, sl, data, info):
        nonlocal finished, compute_s
        st.write_chunk(idx, sl, data, info)
        finished += 1
        compute_s += info["seconds"]
        k = int(np.prod([s.stop - s.start for s in sl]))
        bar.update(k)
        bar.set_postfix_str(f"chunks {finished}/{n_chunks}")
        if log_lines:
            done_sims[0] += k
            now = time.perf_counter()
            if now - last_log[0] >= LOG_EVERY_S or finished == before + len(todo):
                last_log[0] = now
                el = now - t0
                rate = done_sims[0] / el if el > 0 else float("nan")
                left = (n_sims - done_sims[0]) / rate if rate > 0 else float("nan")
                say(f"sweep: chunks {finished}/{n_chunks}, {done_sims[0]}/{n_sims} simulations, {rate:.0f} sim/s, "
                    f"{el:.0f} s elapsed, about {left:.0f} s left")
        if on_chunk is not None:
            on_chunk(idx)

    mode, workers = "in-process", settings.threads
    try:
        if settings.scheduler or settings.cluster:
            mode = "dask"
            workers = _run_dask(config, grid, todo, settings, commit, say, t_chunks)
        else:
            workers = _run_local(config, grid, todo, settings.threads, commit)
    finally:
        bar.close()
        wall = time.perf_counter() - t0
        st.end_run(run_id, chunks=finished - before, wall_s=wall)
    opt = st.optimum()
    return SweepSummary(out=str(out), shape=grid.shape, chunk_shape=chunk_shape, n_chunks=n_chunks,
                        chunks_before=before, chunks_computed=finished - before, simulations=n_sims, wall_s=wall,
                        compute_s=compute_s, mode=mode, workers=workers, optimum=opt, resumed=before > 0,
                        repaired=[list(k) for k in repaired], setup_s=t_chunks[0] - t0)


def _warm_kernel(config: Mapping[str, Any]) -> None:
    """Load (or compile) the kernel of this sweep once, before chunks start on every core at once."""
    if config.get("backend") not in (None, "numba"):
        return
    try:
        from ..sim import simulate_batch
        p = params_from_config(config)
        simulate_batch(p.replace({"scenario.duration_s": 50 * float(p["simulation.dt_s"])}), n=64, threads=1)
    except Exception:   # the chunks themselves report whatever is wrong
        pass


def _run_local(config, grid: Grid, todo, threads: int | None, commit) -> int:
    """Compute chunks in this process on ``threads`` slots (default: every core).

    Each slot runs one chunk at a time as a single-threaded batch (the kernel releases the GIL),
    and takes the next chunk as soon as it is free: cores stay busy however uneven the chunks' costs
    are, and a chunk's Python work (packing, objective, the store write in the main thread)
    overlaps the others' simulation. One slot: chunks in order, each batch on one thread.
    Returns the number of slots.
    """
    from ..sim.backends import default_threads
    slots = max(1, int(threads or default_threads()))
    if slots == 1 or len(todo) <= 1:
        for idx, sl in todo:
            data, info = evaluate_chunk_timed(config, grid.chunk_spec(idx, sl))
            commit(idx, sl, data, info)
        return slots
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
    one = dict(config, threads=1)
    pending = list(todo)[::-1]
    ex = ThreadPoolExecutor(max_workers=slots, thread_name_prefix="pamtune-sweep")
    running: dict[Any, tuple] = {}
    try:
        while pending or running:
            while pending and len(running) < slots + 1:    # one spare: no slot waits for a write
                idx, sl = pending.pop()
                running[ex.submit(evaluate_chunk_timed, one, grid.chunk_spec(idx, sl))] = (idx, sl)
            finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for f in finished:
                idx, sl = running.pop(f)
                data, info = f.result()
                commit(idx, sl, data, info)
    finally:
        ex.shutdown(wait=True, cancel_futures=True)
    return slots


#: How long to wait for a TCP connection to a scheduler before saying it does not answer [s].
PROBE_TIMEOUT_S = 5.0
#: How long the Dask client may take to handshake with a scheduler that accepted the connection [s].
CONNECT_TIMEOUT_S = 20.0


def probe_scheduler(addr: str, timeout: float = PROBE_TIMEOUT_S) -> None:
    """Check that something listens at a Dask scheduler address, in at most ``timeout`` seconds.

    ``tcp://`` and ``tls://`` addresses (port 8786 when none is given) are opened and closed with a
    plain socket: "connection refused" fails at once instead of after the Dask client's
    20-second retry loop. Other schemes (``inproc://``, ``ucx://``, ...) are left to Dask.

    Raises
    ------
    ConfigError
        Naming the address and what happened (refused, no answer, unknown host, malformed).
    """
    if not isinstance(addr, str) or "://" not in addr:
        raise ConfigError("--scheduler", addr, "a Dask scheduler address such as tcp://HOST:8786, or 'local'")
    scheme, rest = addr.split("://", 1)
    if scheme not in ("tcp", "tls"):
        return
    hostport = rest.split("/", 1)[0]
    if hostport.startswith("["):                         # [IPv6]:port
        host, _, port_s = hostport[1:].partition("]")
        port_s = port_s.lstrip(":")
    else:
        host, _, port_s = hostport.rpartition(":") if ":" in hostport else (hostport, "", "")
    try:
        port = int(port_s) if port_s else 8786
        if not 0 < port < 65536:
            raise ValueError
    except ValueError:
        raise ConfigError("--scheduler", addr, "tcp://HOST:PORT with a port in 1..65535") from None
    if not host:
        raise ConfigError("--scheduler", addr, "tcp://HOST:PORT with a host name or address")
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except ConnectionRefusedError:
        raise ConfigError("--scheduler", addr, f"a running Dask scheduler: connection refused at {host}:{port} "
                                               f"(nothing listens there; start one with `dask scheduler --port "
                                               f"{port}`, or use --scheduler local)") from None
    except socket.gaierror as exc:
        raise ConfigError("--scheduler", addr, f"a known host name ({host}: {exc.strerror})") from None
    except (socket.timeout, TimeoutError):
        raise ConfigError("--scheduler", addr, f"a reachable Dask scheduler: no answer from {host}:{port} in "
                                               f"{timeout:g} s (wrong host, or a firewall?)") from None
    except OSError as exc:
        raise ConfigError("--scheduler", addr, f"a reachable Dask scheduler ({host}:{port}: "
                                               f"{exc.strerror or exc})") from None


def _run_dask(config, grid: Grid, todo, settings: SweepSettings, commit, say: Callable[[str], None],
              t_chunks: list[float]) -> int:
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover - distributed is a dependency
        raise ConfigError("--scheduler", settings.scheduler, "dask.distributed installed") from None
    cluster = None
    own_cluster = False
    addr = settings.scheduler
    if addr == "local" or (addr is None and settings.cluster is not None):
        spec = {"kind": "local"} if addr == "local" else settings.cluster
        kind = str(spec.get("kind", "")).lower()
        if kind == "local":
            n = int(spec.get("jobs") or settings.workers or os.cpu_count() or 1)
            say(f"sweep: starting a Dask LocalCluster of {n} worker process(es) (a few seconds)")
        cluster, jobs = _make_cluster(spec, settings.workers)
        own_cluster = True
        if jobs and kind != "local":
            cluster.scale(jobs=jobs)
            say(f"sweep: submitted {jobs} {kind.upper()} job(s); chunks start as soon as the batch system "
                "starts a worker (queue time)")
        client = Client(cluster)
    else:
        probe_scheduler(addr)
        say(f"sweep: connecting to the Dask scheduler at {addr} (up to {CONNECT_TIMEOUT_S:g} s)")
        try:
            client = Client(addr, timeout=f"{CONNECT_TIMEOUT_S:g}s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError("--scheduler", addr, f"a reachable Dask scheduler ({exc})") from None
        except Exception as exc:   # something answered, but not a Dask scheduler (garbage handshake)
            raise ConfigError("--scheduler", addr, "the address of a Dask scheduler: something answers there but "
                                                   f"the Dask handshake failed ({type(exc).__name__}: "
                                                   f"{str(exc)[:120]})") from None
    try:
        def count() -> int:
            info = client.scheduler_info(n_workers=-1) if _has_n_workers_kw(client) else client.scheduler_info()
            return len(info["workers"])
        n_workers = count()
        if n_workers == 0:
            say(f"sweep: the scheduler has no workers yet; waiting for the first (start one with "
                f"`dask worker {client.scheduler.address}`; Ctrl-C stops, the store stays resumable)")
            while True:
                try:
                    client.wait_for_workers(1, timeout=30)
                    break
                except (TimeoutError, OSError):
                    say("sweep: still no worker after another 30 s; waiting")
            n_workers = count()
        say(f"sweep: {len(todo)} chunk(s) on {n_workers} Dask worker(s)")
        if todo:     # every worker loads the kernel now, in parallel, not inside its first chunk
            try:
                client.run(_warm_kernel, dict(config))
            except Exception:
                pass
        t_chunks[0] = time.perf_counter()
        futs = {}
        for idx, sl in todo:
            f = client.submit(evaluate_chunk_timed, config, grid.chunk_spec(idx, sl), pure=False, retries=2,
                              key=f"pamtune-chunk-{'-'.join(map(str, idx))}-{os.getpid()}-{time.time_ns()}")
            futs[f] = (idx, sl)
        for f in as_completed(list(futs)):
            data, info = f.result()
            idx, sl = futs.pop(f)
            commit(idx, sl, data, info)
        return n_workers
    finally:
        client.close()
        if own_cluster and cluster is not None:
            cluster.close()


def _has_n_workers_kw(client) -> bool:
    import inspect
    try:
        return "n_workers" in inspect.signature(client.scheduler_info).parameters
    except (TypeError, ValueError):
        return False
