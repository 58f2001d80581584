"""Compiling the driver's programs ahead of time, and keeping them between processes.

Each program (init, chunk, evaluate, ...) is lowered and compiled once per run for the
exact arguments it will get. Two caches make a second process cheap:

- JAX's persistent compilation cache (`cache_dir`) keeps what XLA compiled, keyed by the
  lowered program: a hit skips XLA's compile but not Python's tracing and lowering.
- The program store (`cache_dir`/programs) keeps the compiled executable itself
  (jax.experimental.serialize_executable), keyed by everything that shapes the program
  without tracing it (`ProgramStore.key`): the run's static configuration (every config
  field except the numbers that enter as data: agents.hparams.data_fields, the float
  physics overrides and randomisation ranges, the seed), the abstract arguments (tree
  structure, shapes, dtypes, shardings), the source of every project module, the
  installed packages' versions, JAX's settings, the devices and the CPU. A hit loads the
  executable without tracing, lowering or compiling; anything else misses and writes a new
  entry. tests/test_cache.py checks that numbers changed as data lower to the same program.

A store entry is an executable, so its folder passes `rlcart.folders.private_folder` and
every entry `private_file_exists` before it is read; a folder that fails turns the store off
with one warning.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import dataclasses
import hashlib
import io
import os
import pickle
import site
import sys
import threading
import time
import warnings
from pathlib import Path

import jax
from jax.experimental import serialize_executable

import rlcart
from agents.hparams import data_fields
from agents.training.config import LOOP_FIELDS
from rlcart import native
from rlcart.folders import private_file_exists, private_folder

try:  # jaxlib's CPU LAPACK kernels, which JAX sets up while lowering a linear-algebra op
    from jax._src.lax.linalg import initialize_lapack
except ImportError:  # moved: the store stays off rather than run a program without them
    initialize_lapack = None

_FORMAT = 1  # bumped when an entry's layout changes

# Outcomes of JAX's persistent compilation cache, counted from jax.monitoring's events in
# the thread that compiles (programs compile side by side, each on a thread of its own).
_EVENTS = threading.local()


def _count_cache_event(event: str, **kwargs) -> None:
    del kwargs
    counter = getattr(_EVENTS, "counter", None)
    if counter is not None and event.startswith("/jax/compilation_cache/cache_"):
        counter[event.rsplit("/", 1)[1]] += 1


jax.monitoring.register_event_listener(_count_cache_event)


def load(store: ProgramStore | None, name: str, args, timings: dict):
    """Program `name` for `args` from `store`, or None (not held, or no store); a hit is
    recorded in timings[name]."""
    if store is None or _device(args) is None:
        return None
    t0 = time.perf_counter()
    compiled = store.load(store.key(name, args), args)
    if compiled is not None:
        load_s = time.perf_counter() - t0
        timings[name] = {"lower_s": 0.0, "compile_s": load_s, "cache": "hit", "store": "hit"}
    return compiled


def lower(jitted, name: str, args, timings: dict):
    """`jitted` lowered for `args` (arrays or jax.ShapeDtypeStructs) in this thread;
    timings[name]["lower_s"]."""
    t0 = time.perf_counter()
    lowered = jitted.lower(*args)
    timings[name] = {"lower_s": time.perf_counter() - t0}
    return lowered


# XLA options for a program that runs once per process (the initial state): LLVM's
# optimisation passes are most of its compile (about 1 s of 2 for PPO's init on a 2-core
# CPU) and buy nothing for a few milliseconds of run time. The programs that run often keep
# XLA's defaults.
ONCE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def _compile(lowered, name: str, timings: dict, options: dict | None = None):
    _EVENTS.counter = collections.Counter()
    t0 = time.perf_counter()
    try:
        compiled = lowered.compile(options)
    finally:
        seen, _EVENTS.counter = _EVENTS.counter, None
    cache = "hit" if seen["cache_hits"] else "miss" if seen["cache_misses"] else "off"
    timings[name].update(compile_s=time.perf_counter() - t0, cache=cache, store="off")
    return compiled


def compile_async(
    lowered, name: str, timings: dict, pool, options: dict | None = None
) -> concurrent.futures.Future:
    """XLA's compile of `lowered` (with XLA `options`, e.g. ONCE) on a thread of `pool` (it
    releases the GIL, so programs compile side by side on a multi-core CPU); timings[name]
    gets compile_s and cache ("hit", "miss" or "off": JAX's persistent cache) when it is
    done."""
    return pool.submit(_compile, lowered, name, timings, options)


def compile_after(
    lowered, name: str, timings: dict, pool, first: concurrent.futures.Future
) -> concurrent.futures.Future:
    """compile_async of `lowered` once the compile of `first` is done: XLA's compile of one
    program already keeps every core busy, so one compiled alongside it takes as long
    overall and makes `first` later. Started after it, it compiles while `first` runs."""

    def run():
        concurrent.futures.wait([first])
        return _compile(lowered, name, timings)

    return pool.submit(run)


class Pending:
    """A program that may still be compiling on a thread (a Future of it, or it):
    called, it waits for the compile once, hands the compiled program to `on_ready`, and
    runs it."""

    def __init__(self, program, on_ready=lambda compiled: None):
        self._program, self._on_ready, self._ready = program, on_ready, False

    def result(self):
        """The compiled program (waiting for its compile)."""
        if not self._ready:
            if isinstance(self._program, concurrent.futures.Future):
                self._program = self._program.result()
            self._ready = True
            self._on_ready(self._program)
        return self._program

    def __call__(self, *args):
        return self.result()(*args)


def keep(store: ProgramStore | None, name: str, args, compiled, timings: dict) -> None:
    """Put program `name`, just compiled for `args`, into `store` (timings[name]["store"]
    "miss"); nothing for one loaded from the store or without a store."""
    if store is None or timings[name].get("store") == "hit" or _device(args) is None:
        return
    timings[name]["store"] = "miss"
    # Only what XLA compiled here: an executable JAX loaded from its own cache serializes
    # without some of its functions (jaxlib 0.10.2 on a CPU: "Function ... not found" when
    # the copy runs), so it is left to a run that compiles it.
    if timings[name]["cache"] != "hit":
        store.save(store.key(name, args), compiled)


def compile_program(jitted, timings: dict, name: str, *args, store: ProgramStore | None = None):
    """`jitted` for `args` (ahead of time: the compiled program never retraces), from
    `store` when it holds it, else lowered and compiled here and kept there;
    timings[name] = {lower_s, compile_s, cache: "hit", "miss" or "off" (JAX's cache, or the
    store's when it holds the program), store: "hit", "miss" or "off"}."""
    compiled = load(store, name, args, timings)
    if compiled is None:
        compiled = _compile(lower(jitted, name, args, timings), name, timings)
        keep(store, name, args, compiled, timings)
    return compiled


def static_config(config, spec, agent_config) -> str:
    """What of a run's configuration shapes its programs: every field except the numbers
    that enter them as data (the seed, the agent's data fields, the physics overrides of
    EnvParams leaves, the randomisation ranges and swept values, whose names stay) and those
    that only steer the host's loop. A changed leaf's shape shows in the arguments."""
    static = rlcart.get_task(config.env).system.static_fields
    blanked = dataclasses.replace(
        config,
        seed=0,
        env_overrides=tuple((k, v) for k, v in config.env_overrides if k in static),
        train_overrides=tuple((k, v) for k, v in config.train_overrides if k in static),
        randomize=tuple(name for name, _ in config.randomize),
        sweep=tuple((name, len(values)) for name, values in config.sweep),
        **{name: None for name in LOOP_FIELDS},
    )
    data = set(data_fields(spec.config_cls))
    agent = {
        f.name: None if f.name in data else getattr(agent_config, f.name)
        for f in dataclasses.fields(agent_config)
    }
    cls = spec.config_cls
    return repr((spec.name, f"{cls.__module__}.{cls.__qualname__}", blanked, agent))


def _source_digest() -> str:
    """sha256 over the source of every module loaded from outside the Python installation
    and its site-packages (this project, a third party's agent), and every .py file of the
    rlcart and agents packages (one imported only while tracing included)."""
    prefixes = {sys.prefix, sys.base_prefix, sys.exec_prefix, *site.getsitepackages()}
    installed = tuple({*prefixes, *map(os.path.realpath, prefixes)})
    files = set()
    for module in list(sys.modules.values()):
        path = getattr(module, "__file__", None)
        if not path or not path.endswith(".py") or path.startswith(installed):
            continue
        if not (path := os.path.realpath(path)).startswith(installed):
            files.add(path)
    for package in ("rlcart", "agents"):
        root = Path(sys.modules[package].__file__).parent
        files.update(str(p.resolve()) for p in root.rglob("*.py"))
    digest = hashlib.sha256()
    for path in sorted(files):
        digest.update(path.encode())
        digest.update(Path(path).read_bytes())
    return digest.hexdigest()


def _installed_packages() -> list[str]:
    """Every installed distribution's name and version (the .dist-info folders)."""
    names = []
    for folder in site.getsitepackages():
        if os.path.isdir(folder):
            names += [n for n in os.listdir(folder) if n.endswith((".dist-info", ".egg-info"))]
    return sorted(names)


def environment_digest() -> str:
    """sha256 of what a compiled program depends on besides its config and arguments: the
    project's source, the installed packages, Python, JAX's settings and XLA's flags, the
    devices and the CPU."""
    devices = [(d.platform, d.device_kind, d.id, d.process_index) for d in jax.devices()]
    settings = sorted((name, repr(value)) for name, value in jax.config.values.items())
    prefixes = ("XLA_", "JAX_", "RLCART_")
    flags = sorted((k, v) for k, v in os.environ.items() if k.startswith(prefixes))
    parts = (
        _FORMAT,
        sys.version,
        _installed_packages(),
        _source_digest(),
        settings,
        flags,
        devices,
        jax.devices()[0].client.platform_version,
        native.cpu_tag(),
    )
    return hashlib.sha256(repr(parts).encode()).hexdigest()


def _abstract(args) -> str:
    """The arguments as a compiled program sees them: tree structure, and each leaf's type
    (shape, dtype, weak type) and sharding."""
    leaves, tree = jax.tree.flatten(args)
    return repr((str(tree), [(str(jax.typeof(x)), repr(x.sharding)) for x in leaves]))


def _in_source_file(obj) -> bool:
    """Whether `obj` is defined in a .py file (whose source `_source_digest` reads)."""
    path = getattr(sys.modules.get(obj.__module__), "__file__", None)
    return bool(path) and path.endswith(".py") and os.path.isfile(path)


def _device(args):
    """The one device that `args` live on, or None when they span several (the store keeps
    only programs on one device: several would need their assignment restored too)."""
    devices = {d for x in jax.tree.leaves(args) for d in x.sharding.device_set}
    return next(iter(devices)) if len(devices) == 1 else None


def _prepare_runtime() -> None:
    """Register what a program that was not lowered in this process may call: jaxlib's
    LAPACK kernels (a QR in an orthogonal initialiser; without them the call is a null
    pointer, as jax.export's own call knows) and rlcart's native step."""
    initialize_lapack()
    native.available()


class ProgramStore:
    """Compiled programs kept in `folder` between processes (this module's docstring)."""

    def __init__(self, folder: Path, static: str):
        self.folder = folder
        self.static = hashlib.sha256((environment_digest() + static).encode()).hexdigest()

    @classmethod
    def open(cls, cache_dir: str | None, spec, static: str) -> ProgramStore | None:
        """The store in `cache_dir`/programs, or None (off): without a cache_dir, with
        several processes, for an agent not defined in a source file (a notebook's cell or
        a `python -c` script: its edits could not change the key), or when the folder
        fails rlcart.folders' checks (one warning)."""
        if cache_dir is None or jax.process_count() > 1 or initialize_lapack is None:
            return None
        if not all(_in_source_file(obj) for obj in (spec.factory, spec.config_cls)):
            return None
        try:
            folder = private_folder(Path(cache_dir) / "programs")
        except OSError as err:
            warnings.warn(
                f"cache_dir={cache_dir!r}: {err}; compiled programs are not kept for this run",
                stacklevel=2,
            )
            return None
        return cls(folder, static)

    def key(self, name: str, args) -> str:
        """The entry's name: program `name` for `args` under this run's static config."""
        digest = hashlib.sha256((self.static + name + _abstract(args)).encode())
        return f"{name}-{digest.hexdigest()[:40]}"

    def _path(self, key: str) -> Path:
        return self.folder / f"{key}.bin"

    def load(self, key: str, args):
        """The compiled program of entry `key`, or None when there is none or it cannot be
        loaded (a warning; it is compiled again and replaced)."""
        path = self._path(key)
        try:
            if not private_file_exists(path):
                return None
            blob, in_tree, out_tree = pickle.loads(path.read_bytes())
            if in_tree != jax.tree.structure((args, {})):
                return None
            _prepare_runtime()
            return serialize_executable.deserialize_and_load(
                blob, in_tree, out_tree, execution_devices=[_device(args)]
            )
        except Exception as err:  # noqa: BLE001 - any bad entry means: compile instead
            warnings.warn(
                f"compiled program {path} not loaded ({err}); removed, compiling it",
                stacklevel=2,
            )
            with contextlib.suppress(OSError):
                path.unlink()
            return None

    def save(self, key: str, compiled) -> None:
        """Write `compiled` as entry `key` (atomically: a reader sees all of it or none);
        a program that cannot be serialized or written is not kept (a warning)."""
        path = self._path(key)
        try:
            with io.BytesIO() as buffer:
                pickle.dump(serialize_executable.serialize(compiled), buffer)
                data = buffer.getvalue()
            partial = path.with_name(f".{path.name}.{os.getpid()}")
            fd = os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "wb") as file:
                file.write(data)
            os.replace(partial, path)
        except Exception as err:  # noqa: BLE001 - the run goes on; the next one compiles
            warnings.warn(f"compiled program {path} not kept ({err})", stacklevel=2)
