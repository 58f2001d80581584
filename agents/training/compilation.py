"""Compiling a run's programs ahead of time, and keeping them between processes.

Each program (init, chunk, evaluate, ...) is lowered and compiled once per run for the
exact arguments it will get. One of two caches makes a second process cheap
(`open_store` picks it):

- JAX's persistent compilation cache (`cache_dir`; `use_compilation_cache`) keeps what XLA
  compiled, keyed by the lowered program: a hit skips XLA's compile but not Python's tracing
  and lowering. It serves the runs the store cannot (several devices or processes).
- The program store (`cache_dir`/programs) keeps the compiled executable itself
  (jax.experimental.serialize_executable), keyed by everything that shapes the program
  without tracing it (`ProgramStore.key`): the run's static configuration (every config
  field except the numbers that enter as data: the agent config's leaves, the float
  physics overrides and randomisation ranges, the seed), the abstract arguments (tree
  structure, shapes, dtypes, shardings), the source of every project module, the
  installed packages' versions, JAX's settings, the devices and the CPU. A hit loads the
  executable without tracing, lowering or compiling; anything else misses and writes a new
  entry. tests/test_cache.py checks that numbers changed as data lower to the same program.

A program the config key misses is lowered, and then looked up again by its lowered text
(`ProgramStore.program_key`): a run that changes only what leaves the program alone (e.g.
`total_steps` for APG) loads it without compiling, and its config key is written for the
next run.

A store entry is an executable, so its folder passes `rlcart.folders.private_folder` and
every entry `private_file_exists` before it is read; a folder that fails turns the store off
with one warning. An entry holds its full key and a sha256 of its bytes, both checked before
the bytes reach XLA; one that fails either check, or whose first call fails, is removed and
its program compiled again (where it cannot be removed, it is ignored and reported once).
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import functools
import hashlib
import os
import pickle
import site
import sys
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import jax
from jax.experimental import serialize_executable
from jax.experimental.compilation_cache import compilation_cache

import rlcart
from agents.training.config import LOOP_FIELDS, check_devices
from rlcart import native
from rlcart.folders import private_file_exists, private_folder

try:  # jaxlib's CPU LAPACK kernels, which JAX sets up while lowering a linear-algebra op
    from jax._src.lax.linalg import initialize_lapack
except ImportError:  # moved: the store stays off rather than run a program without them
    initialize_lapack = None

_FORMAT = 2  # bumped when an entry's layout changes
# An entry: _MAGIC, the sha256 of the rest, and the rest: a pickle of {"format", "key" (the
# full key's text), "program" (the pickled executable)}. The pickle is read only once the
# digest matches, so a damaged entry never reaches pickle or XLA.
_MAGIC = b"rlcart compiled program\n"
_DIGEST_SIZE = hashlib.sha256().digest_size

# Outcomes of JAX's persistent compilation cache, counted from jax.monitoring's events in
# the thread that compiles (programs compile side by side, each on a thread of its own).
_EVENTS = threading.local()


def _count_cache_event(event: str, **kwargs) -> None:
    del kwargs
    counter = getattr(_EVENTS, "counter", None)
    if counter is not None and event.startswith("/jax/compilation_cache/cache_"):
        counter[event.rsplit("/", 1)[1]] += 1


jax.monitoring.register_event_listener(_count_cache_event)


def lower(jitted, name: str, args, timings: dict):
    """`jitted` lowered for `args` (arrays or jax.ShapeDtypeStructs) in this thread;
    timings[name]["lower_s"]."""
    t0 = time.perf_counter()
    lowered = jitted.lower(*args)
    timings[name] = {"lower_s": time.perf_counter() - t0}
    return lowered


# XLA options for a program that runs once per process (the initial state): LLVM's
# optimisation passes are most of its compile (docs/benchmarks.md) and buy nothing for a
# few milliseconds of run time. The programs that run often keep XLA's defaults.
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


def compile_here(jitted, name: str, args, timings: dict, options: dict | None = None):
    """`jitted` lowered and compiled for `args` in this thread, bypassing the store."""
    return _compile(lower(jitted, name, args, timings), name, timings, options)


class Stored:
    """A program loaded from the store (`key`, its entry's `payload`). Its first call is
    waited for: where it fails (an entry that loaded but cannot run), the entry is removed,
    the call runs the program `rebuild()` compiles here instead, and that one is stored in
    its place. Other keys it should be kept under (`keep_as`) are written once its first
    call has run."""

    def __init__(self, compiled, store: ProgramStore, key: StoreKey, payload: bytes, rebuild):
        self.key, self.payload = key, payload
        self._program, self._store, self._rebuild = compiled, store, rebuild
        self._checked, self._aliases = False, [key]

    def keep_as(self, key: StoreKey) -> None:
        """Keep this program under `key` too (at once if its first call has run)."""
        if self._checked:
            self._store.write(key, self.payload)
        else:
            self._aliases.append(key)

    def __call__(self, *args):
        if self._checked:
            return self._program(*args)
        try:
            out = jax.block_until_ready(self._program(*args))
        except Exception as err:  # noqa: BLE001 - whatever it was, compile the program here
            self._store.drop(self.key, f"its first call failed: {err}")
            self._program = self._rebuild()
            out = self._program(*args)
            self.payload = self._store.serialize(self._program)
            for key in self._aliases if self.payload is not None else ():
                self._store.write(key, self.payload)
        else:
            for key in self._aliases[1:]:
                self._store.write(key, self.payload)
        self._checked = True
        return out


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


class Compiler:
    """A run's programs, each compiled ahead of time for the arguments it will get (it never
    retraces) or loaded from `store`: by its config key (`stored`, found without tracing),
    else lowered and found by its lowered text, else compiled by XLA (`compile`), on a
    thread of `pool` where one is given: XLA's compile releases the GIL, so programs compile
    side by side. `keep` puts what was compiled into the store. timings[name] = {lower_s,
    compile_s, cache: "hit", "miss" or "off" (JAX's cache, or the store's when it holds the
    program), store: "hit", "miss" or "off"}."""

    def __init__(self, store: ProgramStore | None, timings: dict, pool=None):
        self.store, self.timings, self.pool = store, timings, pool
        # A store is open only for a run on one device (ProgramStore.open): the default one.
        self.device = None if store is None else jax.devices()[0]
        self._lowered: dict[str, tuple[Any, dict | None]] = {}  # name -> (lowered, options)

    def stored(self, name: str, jitted, args, options: dict | None = None):
        """Program `name` for `args` (arrays) from the store by its config key, or None (not
        held, or no store); a hit is recorded in timings[name]."""
        device = None if self.store is None else _device(args)
        if device is None:
            return None
        t0 = time.perf_counter()
        rebuild = self._rebuild(jitted, name, args, options)
        program = self.store.load(self.store.key(name, args), device, rebuild)
        if program is not None:
            load_s = time.perf_counter() - t0
            hit = {"lower_s": 0.0, "compile_s": load_s, "cache": "hit", "store": "hit"}
            self.timings[name] = hit
        return program

    def compile(self, name: str, jitted, args, options: dict | None = None, after=None):
        """Program `name` lowered here for `args` (arrays or jax.ShapeDtypeStructs), to be
        compiled with XLA `options` (e.g. ONCE): from the store by its lowered text, else
        compiled, on the pool (a Future) once the compile of the Future `after` is done
        (XLA's compile of one program already keeps every core busy, so a second one beside
        it makes the first later; started after it, it compiles while the first runs)."""
        lowered = lower(jitted, name, args, self.timings)
        self._lowered[name] = (lowered, options)
        if self.store is not None and self.device is not None:
            t0 = time.perf_counter()
            key = self.store.program_key(name, lowered, options)
            program = self.store.load(key, self.device, self._rebuild(jitted, name, args, options))
            if program is not None:
                compile_s = time.perf_counter() - t0
                self.timings[name].update(compile_s=compile_s, cache="hit", store="hit")
                return program
        if self.pool is None:
            return _compile(lowered, name, self.timings, options)

        def run():
            if isinstance(after, concurrent.futures.Future):
                concurrent.futures.wait([after])
            return _compile(lowered, name, self.timings, options)

        return self.pool.submit(run)

    def program(self, name: str, jitted, *args):
        """Program `name` for `args`: `stored`, else `compile`d here; kept in the store."""
        compiled = self.stored(name, jitted, args) or self.compile(name, jitted, args)
        self.keep(name, args, compiled)
        return compiled

    def keep(self, name: str, args, compiled) -> None:
        """Put program `name`, compiled or loaded by its lowered text, for `args` (arrays) into
        the store under its config key, and under its lowered text where it was lowered
        here (timings[name]["store"] "miss"); nothing for one loaded by its config key or
        without a store."""
        store = self.store
        if store is None or _device(args) is None:
            return
        config_key = store.key(name, args)
        if isinstance(compiled, Stored):
            if compiled.key != config_key:  # found by its lowered text: the config key too
                compiled.keep_as(config_key)
            return
        if self.timings[name]["cache"] == "hit":  # JAX's cache's (open_store: not kept)
            self.timings[name]["store"] = "miss"
            return
        self.timings[name]["store"] = self.timings[name]["cache"] = "miss"  # the run's cache
        payload = store.serialize(compiled)
        if payload is not None:
            store.write(config_key, payload)
            if name in self._lowered:
                lowered, options = self._lowered[name]
                store.write(store.program_key(name, lowered, options), payload)

    def _rebuild(self, jitted, name, args, options):
        # For a stored program whose first call failed: compiled here instead.
        return functools.partial(compile_here, jitted, name, args, self.timings, options)


def use_compilation_cache(cache_dir: str | None) -> None:
    """Send every program JAX compiles from now on through the persistent compilation cache
    in `cache_dir` (however small or quick to compile: no threshold), or turn the cache off
    (None). JAX keys each entry by the program, its shapes, the backend and the versions,
    so a changed program gets a new entry. Safe to call again with another directory.

    A cache entry is a compiled program: the folder is made with mode 0700 where missing,
    and one that another user owns or could write (`rlcart.folders`) is refused with a
    warning, the run going on with the cache off."""
    if cache_dir is not None:
        try:
            cache_dir = str(private_folder(cache_dir))
        except OSError as err:
            warnings.warn(
                f"cache_dir={cache_dir!r}: {err}; JAX's compilation cache is off for this run",
                stacklevel=2,
            )
            cache_dir = None
    settings = {
        "jax_enable_compilation_cache": cache_dir is not None,
        "jax_compilation_cache_dir": cache_dir,
        "jax_persistent_cache_min_compile_time_secs": 0.0,
        "jax_persistent_cache_min_entry_size_bytes": -1,
    }
    if all(getattr(jax.config, name) == value for name, value in settings.items()):
        return
    for name, value in settings.items():
        jax.config.update(name, value)
    compilation_cache.reset_cache()  # JAX reads the settings again at the next compile


def open_store(config, spec, agent_config) -> ProgramStore | None:
    """The program store of a training run (None: off), with JAX's persistent compilation
    cache set to match: one of the two per run. With the store on, JAX's cache is off: an
    executable JAX loaded from its own cache serializes without some of its functions
    (jaxlib 0.10.2 on a CPU: "Function ... not found" when the copy runs), so such a program
    could never enter the store; the store's lowered-text key does what JAX's cache would.
    With the store off (several devices or processes, an agent from a notebook), JAX's cache
    in `config.cache_dir`. Call it before the run's first program."""
    cache_dir = config.cache_dir
    if cache_dir is not None:
        try:
            private_folder(cache_dir)
        except OSError as err:  # one warning for the folder, not one per cache
            warnings.warn(
                f"cache_dir={cache_dir!r}: {err}; the compilation cache is off for this run",
                stacklevel=2,
            )
            cache_dir = None
    static = static_config(config, spec, agent_config)
    store = ProgramStore.open(cache_dir, spec, static, check_devices(config))
    use_compilation_cache(None if store is not None else cache_dir)
    return store


def static_config(config, spec, agent_config) -> str:
    """What of a run's configuration shapes its programs: every field except the numbers
    that enter them as data (the seed, the agent's data fields, the physics overrides of
    parameter leaves, the randomisation ranges and swept values, whose names stay) and those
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
    agent = str(jax.tree.structure(agent_config))  # its static fields (data are leaves)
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
    shardings = [getattr(x, "sharding", None) for x in jax.tree.leaves(args)]
    devices = {d for s in shardings if s is not None for d in s.device_set}
    return next(iter(devices)) if len(devices) == 1 else None


def _prepare_runtime() -> None:
    """Register what a program that was not lowered in this process may call: jaxlib's
    LAPACK kernels (a QR in an orthogonal initialiser; without them the call is a null
    pointer, as jax.export's own call knows) and rlcart's native step."""
    initialize_lapack()
    native.available()


@dataclasses.dataclass(frozen=True)
class StoreKey:
    """What a stored program is for: `text` holds everything that shapes it (its entry's
    name is a digest of it, and the entry holds it whole)."""

    name: str
    text: str

    @property
    def file_name(self) -> str:
        return f"{self.name}-{hashlib.sha256(self.text.encode()).hexdigest()[:40]}.bin"


class BadEntry(Exception):
    """A store entry that is not the program its name says."""


class ProgramStore:
    """Compiled programs kept in `folder` between processes (this module's docstring)."""

    def __init__(self, folder: Path, static: str):
        self.folder = folder
        self.static = static
        self.environment = environment_digest()
        self._ignored: set[Path] = set()  # entries that could not be removed: not read again

    @classmethod
    def open(
        cls, cache_dir: str | None, spec, static: str, device_count: int = 1
    ) -> ProgramStore | None:
        """The store in `cache_dir`/programs, or None (off): without a cache_dir, with
        several processes or devices (it keeps programs for one device), for an agent not
        defined in a source file (a notebook's cell or a `python -c` script: its edits
        could not change the key), or when the folder fails rlcart.folders' checks (one
        warning)."""
        if cache_dir is None or jax.process_count() > 1 or initialize_lapack is None:
            return None
        if device_count != 1:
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

    def key(self, name: str, args) -> StoreKey:
        """Program `name` for `args` under this run's static config (found without tracing)."""
        return StoreKey(
            name, repr(("config", self.environment, self.static, name, _abstract(args)))
        )

    def program_key(self, name: str, lowered, options: dict | None = None) -> StoreKey:
        """Program `name` as lowered (its text, the tree of its arguments and results), to be
        compiled with XLA `options`."""
        text = hashlib.sha256(lowered.as_text().encode()).hexdigest()
        # The arguments' types too: the text leaves out the arguments a program does not use,
        # which the executable still takes.
        types = (str(lowered.in_tree), repr(lowered.in_avals), repr(lowered.out_info))
        parts = ("lowered", self.environment, name, text, types, sorted((options or {}).items()))
        return StoreKey(name, repr(parts))

    def _path(self, key: StoreKey) -> Path:
        return self.folder / key.file_name

    def load(self, key: StoreKey, device, rebuild) -> Stored | None:
        """The program of entry `key` on `device`, or None when there is none or it is not
        that program (removed with a warning: it is compiled again and replaced)."""
        path = self._path(key)
        if path in self._ignored:
            return None
        try:
            if not private_file_exists(path):
                return None
            payload = self._verified(path.read_bytes(), key)
            blob, in_tree, out_tree = pickle.loads(payload)
            _prepare_runtime()
            compiled = serialize_executable.deserialize_and_load(
                blob, in_tree, out_tree, execution_devices=[device]
            )
        except Exception as err:  # noqa: BLE001 - any bad entry means: compile instead
            self.drop(key, str(err))
            return None
        return Stored(compiled, self, key, payload, rebuild)

    @staticmethod
    def _verified(data: bytes, key: StoreKey) -> bytes:
        """The pickled program of entry `data`, once its digest and its key are checked."""
        head = len(_MAGIC) + _DIGEST_SIZE
        if not data.startswith(_MAGIC) or len(data) < head:
            raise BadEntry("not a program entry of this format")
        body = data[head:]
        if hashlib.sha256(body).digest() != data[len(_MAGIC) : head]:
            raise BadEntry("its sha256 does not match its bytes: damaged")
        entry = pickle.loads(body)
        if entry.get("format") != _FORMAT:
            raise BadEntry(f"format {entry.get('format')!r}, not {_FORMAT}")
        if entry.get("key") != key.text:
            raise BadEntry("it holds another key's program")
        return entry["program"]

    def drop(self, key: StoreKey, why: str) -> None:
        """Remove entry `key`, which is not what its name says (a warning); where it cannot be
        removed, it is ignored for the rest of this process (one warning)."""
        path = self._path(key)
        try:
            path.unlink(missing_ok=True)
        except OSError as err:
            self._ignored.add(path)
            warnings.warn(
                f"compiled program {path} not loaded ({why}); it cannot be removed ({err}), "
                f"so it is ignored: compiling it",
                stacklevel=2,
            )
            return
        warnings.warn(
            f"compiled program {path} not loaded ({why}); removed, compiling it", stacklevel=2
        )

    def serialize(self, compiled) -> bytes | None:
        """`compiled` as an entry's program, or None where it cannot be serialized (a
        warning: it is not kept)."""
        try:
            return pickle.dumps(serialize_executable.serialize(compiled))
        except Exception as err:  # noqa: BLE001 - the run goes on; the next one compiles
            warnings.warn(f"compiled program {compiled} not kept ({err})", stacklevel=2)
            return None

    def write(self, key: StoreKey, payload: bytes) -> None:
        """Write entry `key` holding `payload` (atomically: a reader sees all of it or
        none); one that cannot be written is not kept (a warning)."""
        path = self._path(key)
        if path in self._ignored:
            return
        body = pickle.dumps({"format": _FORMAT, "key": key.text, "program": payload})
        data = _MAGIC + hashlib.sha256(body).digest() + body
        try:
            partial = path.with_name(f".{path.name}.{os.getpid()}")
            fd = os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "wb") as file:
                file.write(data)
            os.replace(partial, path)
        except OSError as err:  # the run goes on; the next one compiles
            warnings.warn(f"compiled program {path} not kept ({err})", stacklevel=2)
