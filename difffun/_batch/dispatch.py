"""Compilation, chunking, memory budgets and sharding of a sweep's chunks over the
devices (``per_device`` or ``spmd``)."""

from __future__ import annotations

import collections
import concurrent.futures
import functools
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from .._progress import progress_bar
from .loop import _fast_chunk
from .plan import _core_point, _needs_samples, _Plan, _scenario_status, _slots

# ------------------------------------------------------------------------------------
# Compilation, chunking and sharding

_TRACES = {"count": 0}  # how often a chunk function was traced (tests: no retrace)
_COMPILED: collections.OrderedDict = collections.OrderedDict()  # LRU of executables
_COMPILED_MAX = 128  # (plan, device or mesh, lanes) entries


def clear_caches() -> None:
    """Forget the compiled sweep programs that difffun keeps in this process.

    :func:`~difffun.sweep` keeps the executables it compiled (up to 128, per plan,
    device and chunk width) and the jitted chunk functions, so that a second sweep of
    the same shape runs without compiling. This frees them; the next sweep compiles
    again. JAX's own caches (of every ``jax.jit`` function, yours too) are left
    alone: ``jax.clear_caches()`` clears those.
    """
    _COMPILED.clear()
    for f in (_chunk_function, _spmd_chunk_function, _problem_function):
        f.cache_clear()


def _local_chunk(plan: _Plan):
    """One device's share of a chunk, as a traceable function of (base, values)."""

    def local(base, values):
        _TRACES["count"] += 1
        if plan.engine == "fast":
            return _fast_chunk(plan, base, values)
        return jax.vmap(lambda v: _core_point(plan, base, v))(values)

    return local


@functools.lru_cache(maxsize=64)
def _chunk_function(plan: _Plan):
    """The jitted single-device chunk function (``dispatch="per_device"``).

    There is deliberately no ``shard_map`` here: every device runs this very program,
    compiled for one device (:func:`_compiled`), so that a point's result does not
    depend on how many devices share the chunk. An SPMD program over an N-device mesh
    (:func:`_spmd_chunk_function`) is compiled through XLA's SPMD partitioner
    pipeline, whose clean-up passes (CSE, DCE) run before the algebraic simplifier;
    the simplifier's value-changing rewrites (re-association of products and
    quotients) then land elsewhere than in the single-device compile, and results
    differ in the last bits (1e-11 relative in peak accelerations, which are
    differences of large tensions).
    """
    return jax.jit(_local_chunk(plan))


@functools.lru_cache(maxsize=16)
def _spmd_chunk_function(plan: _Plan, mesh: Mesh):
    """The jitted SPMD chunk function over a 1-D mesh (``dispatch="spmd"``).

    ``jax.shard_map`` of the same per-device body, the points split over the mesh
    axis ``"points"`` and the base replicated: one program, compiled once by XLA's
    SPMD partitioner for every device of every process. Its results agree with the
    single-device program's to ~1e-11 relative, not bit for bit (see
    :func:`_chunk_function`).
    """
    sharded = jax.shard_map(
        _local_chunk(plan),
        mesh=mesh,
        in_specs=(P(), P("points")),
        out_specs=P("points"),
        check_vma=False,
    )
    return jax.jit(sharded)


@functools.lru_cache(maxsize=64)
def _problem_function(plan: _Plan):
    return jax.jit(
        jax.vmap(lambda base, v: _scenario_status(plan, base, v), in_axes=(None, 0))
    )


def _memory_budget(devices) -> int:
    """Bytes one chunk may use on one device: half of what is free."""
    dev = devices[0]
    try:
        stats = dev.memory_stats()
    except Exception:  # noqa: BLE001 - CPU devices may not implement it
        stats = None
    if stats and "bytes_limit" in stats:
        free = stats["bytes_limit"] - stats.get("bytes_in_use", 0)
        return max(int(0.5 * free), 1 << 26)
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = 4 << 30
    # CPU devices share the host memory.
    return max(int(0.5 * avail / max(len(devices), 1)), 1 << 26)


def _estimate_point_bytes(plan: _Plan, n_state: int) -> int:
    """A-priori memory per point (bytes) before the compiled figure is known."""
    small = 8 * n_state * 24 + 4096  # state, FSAL derivative, stages, scalars
    if plan.engine == "fast":
        if plan.along_steps or not _needs_samples(plan.metrics):
            return small
        # the sample buffer, and ~16 observed signals over the samples afterwards
        rows = plan.n_samples + _slots(plan)
        return small + 8 * rows * n_state + 8 * plan.n_samples * 16
    # core: simulate() keeps every sample of every signal (and diffrax its buffers).
    return small + 8 * plan.n_samples * (3 * n_state + 3 * 16)


def _lanes_per_device(n_points: int, n_dev: int, target: int, cap: int) -> int:
    per = max(1, math.ceil(n_points / n_dev))
    lanes = 1 << max(0, math.ceil(math.log2(per)))  # powers of two: reuse compiles
    return max(1, min(lanes, target, cap))


def _default_target(platform: str, plan: _Plan) -> int:
    if platform == "cpu":
        return 1024 if plan.engine == "fast" else 256
    return 1 << 16 if plan.engine == "fast" else 4096


def _to_mesh(arrays: dict[str, np.ndarray], sharding: NamedSharding) -> dict:
    """Put a chunk on the mesh: global arrays with the point axis split across the
    devices (on several processes each process supplies only its own shards)."""
    if jax.process_count() == 1:
        return {k: jax.device_put(v, sharding) for k, v in arrays.items()}
    return {
        k: jax.make_array_from_callback(v.shape, sharding, lambda idx, v=v: v[idx])
        for k, v in arrays.items()
    }


def _assemble(outs: list[dict], sharding: NamedSharding) -> dict:
    """This process's per-device results (``dispatch="per_device"``) as global arrays
    sharded like the chunk (``jax.make_array_from_single_device_arrays``: no copy)."""
    n = sharding.mesh.devices.size * int(outs[0]["status"].shape[0])
    return {
        k: jax.make_array_from_single_device_arrays(
            (n,), sharding, [o[k] for o in outs]
        )
        for k in outs[0]
    }


def _from_mesh(tree) -> dict:
    """One chunk's result (global arrays on the mesh) as NumPy, on every process."""
    if jax.process_count() == 1:
        return jax.tree_util.tree_map(np.asarray, tree)
    from jax.experimental import multihost_utils

    return jax.tree_util.tree_map(
        np.asarray, multihost_utils.process_allgather(tree, tiled=True)
    )


class _Progress:
    """The sweep's progress (difffun's one bar, tqdm) over the points, chunk by chunk."""

    def __init__(self, total: int, points: int, show: bool | None):
        self.total = total
        self.bar = progress_bar(points, "sweep", "sim", show)

    def __call__(self, done: int, points_done: int):
        self.bar.update(points_done - self.bar.n)
        self.bar.set_postfix_str(f"chunk {done}/{self.total}", refresh=False)
        if done >= self.total:
            self.bar.close()



class _Runner:
    """A sweep's compiled chunk function(s) and how to launch one chunk on the mesh."""

    def __init__(self, plan, mesh, mine, dispatch):
        self.plan, self.mesh, self.mine, self.dispatch = plan, mesh, mine, dispatch
        self.sharding = NamedSharding(mesh, P("points"))

    def compile(self, base_tree, values, lanes, budget, *, adjustable):
        """Compile (or fetch) for ``lanes`` points per device; put the base on the
        devices. Returns (compile seconds, bytes per point, lanes)."""
        if self.dispatch == "spmd":
            self.compiled, compile_s, per_point, lanes = _compiled_spmd(
                self.plan, self.mesh, base_tree, values, lanes, budget,
                adjustable=adjustable,
            )
            self.n_exe = 1
            self.base_dev = jax.device_put(base_tree, NamedSharding(self.mesh, P()))
        else:
            self.executables, compile_s, per_point, lanes = _compiled(
                self.plan,
                [d for _, d in self.mine],
                base_tree,
                values,
                lanes,
                budget,
                adjustable=adjustable,
            )
            self.n_exe = len(self.executables)
            self.base_on = [jax.device_put(base_tree, d) for _, d in self.mine]
        return compile_s, per_point, lanes

    def launch(self, piece: dict):
        """One chunk (NumPy columns) on the mesh, computed asynchronously; the result
        is a dict of global arrays sharded like the chunk."""
        piece = _to_mesh(piece, self.sharding)
        if self.dispatch == "spmd":
            return self.compiled(self.base_dev, piece)
        # Every device's shard through the same single-device program (one compile
        # per device of one HLO module), on `lanes` points each.
        local = {
            k: {s.device: s.data for s in a.addressable_shards}
            for k, a in piece.items()
        }
        res = [
            exe(b, {k: local[k][d] for k in piece})
            for (_, d), exe, b in zip(
                self.mine, self.executables, self.base_on, strict=True
            )
        ]
        return _assemble(res, self.sharding)


def _run_chunks(runner: _Runner, pad: dict, n_chunks, chunk, n_points, report):
    """Launch every chunk, keeping one queued while the previous one finishes.

    Returns the chunks' results as NumPy (in order) and where each device's share
    lived (device name -> points).
    """
    outs: list = []
    shards: dict = {}
    pending: list = []

    def collect(out):
        if not shards:
            # Where each share lives: the devices that hold the result's shards.
            for piece in out["status"].addressable_shards:
                shards[str(piece.device)] = int(piece.data.shape[0])
        outs.append(_from_mesh(out))
        if report is not None:
            report(len(outs), min(len(outs) * chunk, n_points))

    for i in range(n_chunks):
        piece = {k: v[i * chunk : (i + 1) * chunk] for k, v in pad.items()}
        pending.append(runner.launch(piece))
        if len(pending) == 2:  # keep one chunk queued while the previous one finishes
            collect(pending.pop(0))
    while pending:
        collect(pending.pop(0))
    return outs, shards


def _compiled(plan, devices, base_tree, values, lanes, budget, *, adjustable):
    """The compiled chunk function for ``lanes`` points, one executable per device.

    Every executable is compiled from the same single-device HLO module (the jitted
    :func:`_chunk_function`, traced once), differing only in the device it is bound
    to, so that every device runs the same code. The per-point memory comes from
    XLA's ``memory_analysis`` of the compiled chunk; if a chunk would exceed
    ``budget`` bytes per device, the lanes are halved and the chunk recompiled
    (``adjustable``). The devices' executables compile concurrently where the host
    has cores to spare (XLA releases the GIL) and are cached (LRU) per device; N
    devices cost N compiles of the same module, once per process.
    """
    fn = _chunk_function(plan)

    def key_of(device, lanes):
        return (
            plan,
            "per_device",
            device.id,
            lanes,
            jax.tree_util.tree_structure(base_tree),
            tuple(jnp.shape(x) for x in jax.tree_util.tree_leaves(base_tree)),
            tuple(sorted(values)),
        )

    def lower_for(device, lanes):
        one = jax.sharding.SingleDeviceSharding(device)
        spec = {
            k: jax.ShapeDtypeStruct((lanes,), jnp.float64, sharding=one) for k in values
        }
        base_spec = jax.tree_util.tree_map(
            lambda x: jax.ShapeDtypeStruct(
                jnp.shape(x), jnp.result_type(x), sharding=one
            ),
            base_tree,
        )
        return fn.lower(base_spec, spec)

    def compile_all(devs, lanes):
        # Lower in this thread (tracing is not thread-safe), compile in a pool.
        lowered = [lower_for(d, lanes) for d in devs]
        if len(lowered) == 1:
            return [lowered[0].compile()]
        # XLA's CPU compiler already splits its code generation over threads: on a
        # small host, concurrent compiles only contend (measured on 2 cores: 3
        # compiles in 2 threads took 1.4x the serial time).
        workers = min(len(lowered), max(1, (os.cpu_count() or 1) // 2))
        if workers == 1:
            return [lw.compile() for lw in lowered]
        with concurrent.futures.ThreadPoolExecutor(workers) as pool:
            return list(pool.map(lambda lw: lw.compile(), lowered))

    t0 = time.perf_counter()
    compiled_any = False
    while True:
        missing = [d for d in devices if key_of(d, lanes) not in _COMPILED]
        if not missing:
            break
        compiled_any = True
        built = compile_all(missing, lanes)
        per_point = _per_point_bytes(built[0], lanes)
        if adjustable and per_point and lanes > 1 and per_point * lanes > budget:
            lanes = max(1, lanes // 2)
            continue
        for d, c in zip(missing, built, strict=True):
            _COMPILED[key_of(d, lanes)] = (c, per_point)
        break
    per_point = _COMPILED[key_of(devices[0], lanes)][1]
    executables = []
    for d in devices:
        _COMPILED.move_to_end(key_of(d, lanes))
        executables.append(_COMPILED[key_of(d, lanes)][0])
    while len(_COMPILED) > _COMPILED_MAX:
        _COMPILED.popitem(last=False)
    compile_s = time.perf_counter() - t0 if compiled_any else 0.0
    return executables, compile_s, per_point, lanes


def _per_point_bytes(compiled, lanes: int) -> int | None:
    """Bytes per point (on one device) from XLA's ``memory_analysis``, if reported."""
    try:
        ma = compiled.memory_analysis()
        total = (
            ma.temp_size_in_bytes + ma.argument_size_in_bytes + ma.output_size_in_bytes
        )
        return int(math.ceil(total / lanes))
    except Exception:  # noqa: BLE001 - not every backend reports it
        return None


def _compiled_spmd(plan, mesh, base_tree, values, lanes, budget, *, adjustable):
    """The compiled SPMD chunk function for ``lanes`` points per device (cached).

    One compile, by XLA's SPMD partitioner, of :func:`_spmd_chunk_function` for the
    whole mesh (every process compiles the same program for all devices). Memory
    and the halving of ``lanes`` as in :func:`_compiled` (``memory_analysis`` of an
    SPMD executable is per device).
    """
    n_dev = mesh.devices.size
    t0 = time.perf_counter()
    compiled_any = False
    while True:
        key = (
            plan,
            "spmd",
            tuple(d.id for d in mesh.devices.flat),
            lanes,
            jax.tree_util.tree_structure(base_tree),
            tuple(jnp.shape(x) for x in jax.tree_util.tree_leaves(base_tree)),
            tuple(sorted(values)),
        )
        hit = _COMPILED.get(key)
        if hit is not None:
            break
        compiled_any = True
        points = NamedSharding(mesh, P("points"))
        replicated = NamedSharding(mesh, P())
        spec = {
            k: jax.ShapeDtypeStruct((lanes * n_dev,), jnp.float64, sharding=points)
            for k in values
        }
        base_spec = jax.tree_util.tree_map(
            lambda x: jax.ShapeDtypeStruct(
                jnp.shape(x), jnp.result_type(x), sharding=replicated
            ),
            base_tree,
        )
        compiled = _spmd_chunk_function(plan, mesh).lower(base_spec, spec).compile()
        per_point = _per_point_bytes(compiled, lanes)
        if adjustable and per_point and lanes > 1 and per_point * lanes > budget:
            lanes = max(1, lanes // 2)
            continue
        _COMPILED[key] = (compiled, per_point)
        break
    _COMPILED.move_to_end(key)
    compiled, per_point = _COMPILED[key]
    while len(_COMPILED) > _COMPILED_MAX:
        _COMPILED.popitem(last=False)
    compile_s = time.perf_counter() - t0 if compiled_any else 0.0
    return compiled, compile_s, per_point, lanes
