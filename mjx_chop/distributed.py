"""One command on several processes: JAX's distributed runtime, a mesh over every device, and a
launcher for N processes on this machine.

A run is one *layout*: ``num_processes`` processes (one coordinator, process 0), each with its
local devices (one CPU device per process on CPU; its GPUs on a GPU node), joined in one mesh
with the axis ``DATA_AXIS``. The trainer shards its envs over that axis
(``control.ppo.data_parallel``); jobs with independent pieces (styles) split them by process.

How processes find each other, first match wins:

1. ``MJX_CHOP_COORDINATOR`` (host:port), ``MJX_CHOP_NUM_PROCESSES``, ``MJX_CHOP_PROCESS_ID`` —
   what ``mjx-chop --processes N …`` sets for the N processes it starts on this machine, and what a
   user sets by hand on each host of a cluster;
2. otherwise JAX's own detection (``jax.distributed.initialize()`` without arguments: SLURM,
   Open MPI, …) when ``MJX_CHOP_DISTRIBUTED=auto``;
3. otherwise one process (no runtime started).

On CPU the collectives go through gloo (``jax_cpu_collectives_implementation``), which must be
chosen before JAX starts its backend: call ``initialize`` before creating any array.
"""
from __future__ import annotations

import dataclasses
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from mjx_chop.errors import ConfigError

DATA_AXIS = "data"
ENV_COORDINATOR = "MJX_CHOP_COORDINATOR"
ENV_NUM_PROCESSES = "MJX_CHOP_NUM_PROCESSES"
ENV_PROCESS_ID = "MJX_CHOP_PROCESS_ID"
ENV_AUTO = "MJX_CHOP_DISTRIBUTED"
ENV_TIMEOUT = "MJX_CHOP_DISTRIBUTED_TIMEOUT_S"
ENV_CPUS = "MJX_CHOP_CPUS"  # comma list of cores this process is pinned to (``mjx_chop.pin_cpus``)
DEFAULT_TIMEOUT_S = 120


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where this process sits: ``process_id`` of ``num_processes``; ``mesh`` spans every device of
    every process along ``DATA_AXIS`` (process-major order)."""

    process_id: int
    num_processes: int
    mesh: Any  # jax.sharding.Mesh

    @property
    def shards(self) -> int:
        """Data shards: devices over all processes."""
        return int(self.mesh.size)

    @property
    def is_coordinator(self) -> bool:
        return self.process_id == 0

    def mine(self, items: Sequence[Any]) -> list[Any]:
        """This process's share of independent work items (round-robin: item i → process i mod N)."""
        return [x for i, x in enumerate(items) if i % self.num_processes == self.process_id]


_LAYOUT: Layout | None = None


def _int_env(name: str, low: int) -> int:
    text = os.environ[name]
    try:
        value = int(text)
    except ValueError:
        raise ConfigError(f"{name}={text!r} is not an integer") from None
    if value < low:
        raise ConfigError(f"{name}={value} must be ≥ {low}")
    return value


def requested() -> dict[str, Any] | None:
    """The layout the environment asks for (coordinator, num_processes, process_id; None for JAX's
    own detection), or None for a single process."""
    if os.environ.get(ENV_COORDINATOR):
        for name in (ENV_NUM_PROCESSES, ENV_PROCESS_ID):
            if name not in os.environ:
                raise ConfigError(f"{ENV_COORDINATOR} is set but {name} is not; set all three "
                                  f"({ENV_COORDINATOR}, {ENV_NUM_PROCESSES}, {ENV_PROCESS_ID})")
        n = _int_env(ENV_NUM_PROCESSES, 1)
        pid = _int_env(ENV_PROCESS_ID, 0)
        if pid >= n:
            raise ConfigError(f"{ENV_PROCESS_ID}={pid} must be < {ENV_NUM_PROCESSES}={n}")
        return {"coordinator": os.environ[ENV_COORDINATOR], "num_processes": n, "process_id": pid}
    auto = os.environ.get(ENV_AUTO, "")
    if auto == "auto":
        return {"coordinator": None, "num_processes": None, "process_id": None}
    if auto not in ("", "off"):
        raise ConfigError(f"{ENV_AUTO}={auto!r}; allowed: auto, off")
    return None


def initialize(timeout_s: float | None = None) -> Layout:
    """Join the layout the environment asks for (see the module docstring) and return it; a single
    process gets a one-process layout over its local devices. Idempotent. A coordinator that does
    not answer within ``timeout_s`` (default ``MJX_CHOP_DISTRIBUTED_TIMEOUT_S`` or 120 s) is a
    ``ConfigError`` naming it."""
    global _LAYOUT
    if _LAYOUT is not None:
        return _LAYOUT
    want = requested()
    import jax
    from jax.sharding import Mesh

    if want is not None:
        if timeout_s is None:
            timeout_s = float(os.environ.get(ENV_TIMEOUT, DEFAULT_TIMEOUT_S))
        if want["coordinator"] and want["process_id"] > 0:
            # JAX's client ends the process (SIGABRT) when it cannot register: probe first
            _wait_for_coordinator(want["coordinator"], want["process_id"], want["num_processes"], timeout_s)
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        try:
            jax.distributed.initialize(coordinator_address=want["coordinator"], num_processes=want["num_processes"],
                                       process_id=want["process_id"], initialization_timeout=int(max(1, timeout_s)))
        except Exception as e:  # the runtime raises RuntimeError / XlaRuntimeError / ValueError
            where = want["coordinator"] or "the cluster's coordinator (JAX's detection)"
            raise ConfigError(f"could not join the distributed run at {where} as process {want['process_id']} of "
                              f"{want['num_processes']} within {timeout_s:.0f} s: {str(e).splitlines()[0][:300]}") from None
    devices = np.array(jax.devices())
    _LAYOUT = Layout(process_id=jax.process_index(), num_processes=jax.process_count(),
                     mesh=Mesh(devices, (DATA_AXIS,)))
    return _LAYOUT


def _wait_for_coordinator(address: str, process_id: int, num_processes: int, timeout_s: float) -> None:
    """Return once ``address`` (host:port) accepts a TCP connection; ``ConfigError`` after
    ``timeout_s`` without one."""
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"{ENV_COORDINATOR}={address!r} is not host:port")
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=min(2.0, timeout_s)):
                return
        except OSError as e:
            if time.monotonic() > deadline:
                raise ConfigError(f"could not join the distributed run at {address} as process {process_id} of "
                                  f"{num_processes} within {timeout_s:.0f} s: nothing answers there ({e}); start "
                                  "process 0 (the coordinator) there, or set the right address") from None
            time.sleep(0.25)


def layout() -> Layout:
    """The layout ``initialize`` joined (a one-process layout if it was never called)."""
    return _LAYOUT or initialize()


_BARRIERS: dict[str, int] = {}
BARRIER_TIMEOUT_S = 7 * 24 * 3600  # a process may wait for the others' share of a long job


def barrier(name: str, timeout_s: float = BARRIER_TIMEOUT_S) -> None:
    """Every process waits here until all have arrived (no-op for one process). Uses the
    coordination service's barrier (no device collective, so waiting hours for another process's
    share of the work does not hit a collective's timeout); each call of a name is a new barrier."""
    lay = layout()
    if lay.num_processes == 1:
        return
    count = _BARRIERS[name] = _BARRIERS.get(name, 0) + 1
    from jax._src import distributed as jax_distributed  # the runtime's client: no public barrier API

    client = jax_distributed.global_state.client
    if client is None:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(f"{name} #{count}")
        return
    client.wait_at_barrier(f"mjx_chop: {name} #{count}", int(timeout_s * 1000))


def compiled_in_step(fn: Callable, name: str, lay: "Layout | None" = None) -> Callable:
    """``fn`` (a ``jax.jit`` function whose program holds cross-process collectives) called so that
    every process has finished compiling before any runs it: on the first call for each input
    signature (tree, shapes, dtypes, shardings) it is compiled ahead of time, then the processes meet
    at a coordination-service ``barrier``. Without it a process that compiles more slowly than the
    others (a busy core) leaves them waiting inside the first collective, whose Gloo rendezvous gives
    up after a fixed 30 s. One process: ``fn`` itself."""
    lay = lay or layout()
    if lay.num_processes == 1:
        return fn
    import jax

    executables: dict[Any, Any] = {}

    def signature(args: tuple) -> Any:
        leaves, tree = jax.tree.flatten(args)
        return tree, tuple((getattr(a, "shape", None), str(getattr(a, "dtype", type(a))), getattr(a, "sharding", None))
                           for a in leaves)

    def call(*args: Any) -> Any:
        key = signature(args)
        exe = executables.get(key)
        if exe is None:
            exe = executables[key] = fn.lower(*args).compile()
            barrier(f"compiled {name}")
        return exe(*args)

    return call


# ------------------------------------------------------------------ global arrays ↔ host arrays
def replicated(tree: Any, lay: Layout | None = None) -> Any:
    """Host values (the same on every process) as global arrays replicated over the mesh."""
    import jax
    from jax.sharding import NamedSharding, PartitionSpec as P

    lay = lay or layout()
    sharding = NamedSharding(lay.mesh, P())
    return jax.tree.map(lambda a: _from_global(a, sharding), tree)


def sharded(tree: Any, lay: Layout | None = None) -> Any:
    """Host arrays of the global batch (axis 0) as global arrays split over the mesh's data axis;
    each process keeps its own rows. A batch the shards do not divide is a ``ConfigError``."""
    import jax
    from jax.sharding import NamedSharding, PartitionSpec as P

    lay = lay or layout()
    sharding = NamedSharding(lay.mesh, P(DATA_AXIS))

    def one(a):
        n = (jax.random.key_data(a) if _is_key(a) else np.asarray(a)).shape[0]
        if n % lay.shards:
            raise ConfigError(f"a batch of {n} cannot be split over {lay.shards} data shards "
                              f"({lay.num_processes} processes); choose a process count that divides it")
        return _from_global(a, sharding)

    return jax.tree.map(one, tree)


def to_host(tree: Any) -> Any:
    """Global (or local) arrays → numpy arrays of their global value on every process (typed PRNG
    keys stay keys)."""
    import jax
    from jax.experimental import multihost_utils

    def one(a):
        if not isinstance(a, jax.Array):
            return np.asarray(a)
        if _is_key(a):
            impl = jax.random.key_impl(a)
            return jax.random.wrap_key_data(to_host(jax.random.key_data(a)), impl=impl)
        if a.is_fully_addressable:
            return np.asarray(a)
        if a.is_fully_replicated:
            return np.asarray(a.addressable_data(0))
        return np.asarray(multihost_utils.process_allgather(a, tiled=True))

    return jax.tree.map(one, tree)


def _is_key(a: Any) -> bool:
    import jax
    import jax.numpy as jnp

    return isinstance(a, jax.Array) and jnp.issubdtype(a.dtype, jax.dtypes.prng_key)


def _from_global(a: Any, sharding: Any) -> Any:
    """A global array with ``sharding`` from a value every process holds in full."""
    import jax

    if _is_key(a):
        impl = jax.random.key_impl(a)
        return jax.random.wrap_key_data(_from_global(np.asarray(jax.random.key_data(a)), sharding), impl=impl)
    a = np.asarray(a)
    return jax.make_array_from_callback(a.shape, sharding, lambda index: a[index])


# ------------------------------------------------------------------ launching N local processes
def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def core_groups(processes: int) -> list[set[int]] | None:
    """This process's CPU cores split into ``processes`` disjoint groups (process i pinned to group
    i), or None where that is not possible (fewer cores than processes, no affinity API). XLA
    sizes its CPU thread pool by the affinity mask: unpinned, N processes each started a pool
    as large as the machine and their threads competed for the same cores (2 processes on 2
    cores: 0.72–1.0 of one process's samples/s, notes of issue 16)."""
    if processes < 2 or not hasattr(os, "sched_getaffinity"):
        return None
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < processes:
        return None
    size = len(cores) // processes
    return [set(cores[i * size:(i + 1) * size]) for i in range(processes)]


def launch_local(argv: Sequence[str], processes: int, threads_per_process: int | None = None,
                 timeout_s: float | None = None, quiet_workers: bool = True,
                 program: Sequence[str] = ("-m", "mjx_chop.cli")) -> int:
    """Run ``python -m mjx_chop.cli argv`` (``python *program argv``) as ``processes`` processes on 127.0.0.1 (process 0 the
    coordinator; one process runs without the distributed runtime) and wait for all; returns the first non-zero exit status (the others are then
    stopped) or 0. Worker processes' stdout is dropped when ``quiet_workers`` (the coordinator
    prints the progress); their stderr is kept. ``threads_per_process``: native-backend threads of
    each (default: this machine's cores ÷ processes, at least 1). Each process is pinned to its own
    cores (``core_groups``, through ``MJX_CHOP_CPUS``) where the machine has enough."""
    if processes < 1:
        raise ConfigError(f"--processes={processes} must be ≥ 1")
    threads = threads_per_process or max(1, (os.cpu_count() or 1) // processes)
    coordinator = f"127.0.0.1:{free_port()}"
    groups = core_groups(processes)
    procs = []
    for pid in range(processes):
        env = dict(os.environ, MJX_CHOP_THREADS=str(threads))
        for name in (ENV_COORDINATOR, ENV_NUM_PROCESSES, ENV_PROCESS_ID):
            env.pop(name, None)
        if processes > 1:  # one process runs without the runtime
            env.update({ENV_COORDINATOR: coordinator, ENV_NUM_PROCESSES: str(processes), ENV_PROCESS_ID: str(pid)})
        out = subprocess.DEVNULL if quiet_workers and pid else None
        if groups is not None:  # applied by the child as it imports mjx_chop (no fork of this process)
            env[ENV_CPUS] = ",".join(map(str, sorted(groups[pid])))
        procs.append(subprocess.Popen([sys.executable, *program, *argv], env=env, stdout=out))
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    first_failed: tuple[int, int] | None = None  # (process, status)
    try:
        while any(p.poll() is None for p in procs):
            failed = [(i, p.returncode) for i, p in enumerate(procs) if p.returncode not in (None, 0)]
            if failed:
                first_failed = failed[0]
                break
            if deadline is not None and time.monotonic() > deadline:
                first_failed = (-1, 124)
                break
            time.sleep(0.2)
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    if first_failed is None:
        first_failed = next(((i, p.returncode) for i, p in enumerate(procs) if p.returncode), None)
    if first_failed is None:
        return 0
    pid, code = first_failed
    if pid < 0:
        print(f"mjx-chop: error: the {processes} processes did not finish within {timeout_s:.0f} s; stopped",
              file=sys.stderr)
        return 124
    how = f"signal {-code}" if code < 0 else f"exit status {code}"
    print(f"mjx-chop: error: process {pid} of {processes} ended with {how} (its messages above); the others were "
          "stopped", file=sys.stderr)
    return code if code > 0 else 1
