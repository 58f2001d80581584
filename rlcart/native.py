"""The native CPU step: `csrc/cartpole_step.cc`, built on first use and called through XLA's FFI.

XLA compiles `VecEnv`'s step into more than twenty kernels on a CPU (its fusion heuristics
split the shared sin/cos and accelerations across kernels), and at 4,096 envs each step
costs more in kernel launches and memory traffic than in arithmetic. For the common case,
Gymnasium's CartPole-v1 (`rlcart.systems.cartpole.CARTPOLE_V1`'s functions, Euler or semi-implicit
Euler, no optional physics term, float32, integer actions), `VecEnv` on a CPU instead calls
one C++ kernel per device per step that computes the same float32 operations in the same
order, env by env (`tests/test_native.py` checks it against the JAX step). Everything else,
and every derivative (a `custom_jvp` whose rule is JAX's own step), runs the JAX step.

The kernel is compiled once per machine, by `make setup` (`rlcart.native.main`) or at
the latest by the first `import rlcart` (`prebuild`), never inside a training run, with the
system's C++ compiler against jaxlib's
FFI headers (`jax.ffi.include_dir()`) into the first private folder of `build_folders()`
(`rlcart.folders`: this user's, mode 0700, writable by no one else), keyed by the source,
the jaxlib version, the compiler, its flags and the CPU; loading it registers the FFI
target. Without a compiler, or with `RLCART_NATIVE=0` in the environment, `available()` is
False (the reason is in `unavailable_reason()`; a failed or refused build also warns, once)
and `VecEnv` runs the JAX step everywhere.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import jaxlib
import numpy as np

from rlcart.env import Task
from rlcart.folders import UnsafeFolder, private_file_exists, private_folder, user_cache_dir
from rlcart.systems.cartpole import (
    CARTPOLE_V1,
    GYMNASIUM_START,
    CartPoleEnvState,
    CartPoleParams,
    CartPoleState,
    inertia_factor,
)

TARGET = "rlcart_cartpole_step"
SOURCE = Path(__file__).with_name("csrc") / "cartpole_step.cc"
_FLAGS = (
    "-O3",
    "-march=native",
    "-mprefer-vector-width=512",
    "-std=c++17",
    "-shared",
    "-fPIC",
    "-w",
)


def _compiler() -> str | None:
    return os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++")


def cpu_tag() -> str:
    """The CPU that code compiled for this host (-march=native, XLA's) depends on: the
    model name and instruction-set flags of /proc/cpuinfo (x86), or the CPU part and
    features (Arm), each distinct line once, in the file's order."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    wanted = ("model name", "flags", "CPU part", "Features")
    tag = dict.fromkeys(line for line in lines if line.split(":")[0].strip() in wanted)
    return "\n".join(tag) or platform.processor() or platform.machine()


def _library_name(compiler: str) -> str:
    """The library's file name, keyed by the source, jaxlib, the compiler, its flags and
    the CPU."""
    parts = [SOURCE.read_bytes(), jaxlib.__version__.encode(), compiler.encode()]
    parts += [cpu_tag().encode(), *(f.encode() for f in _FLAGS)]
    digest = hashlib.sha256(b"\0".join(parts)).hexdigest()[:16]
    return f"cartpole_step-{digest}.so"


def build_folders() -> tuple[str, str]:
    """Where the library is built and loaded from: the user's cache folder, or when that
    is not private (`rlcart.folders`) or cannot be made, `<tempdir>/rlcart-native-<uid>`."""
    fallback = os.path.join(tempfile.gettempdir(), f"rlcart-native-{os.geteuid()}")
    return user_cache_dir("native"), fallback


def _folder() -> Path:
    """The first of `build_folders()` that is private (made with mode 0700 if missing)."""
    refused = []
    for candidate in build_folders():
        try:
            return private_folder(candidate)
        except OSError as err:
            refused.append(str(err))
    raise UnsafeFolder("no private folder to build in: " + "; ".join(refused))


def _build(compiler: str) -> Path:
    """The shared library for this source, jaxlib and CPU: from the build folder, or
    compiled into it (written under a temporary name and renamed, so concurrent builds are
    safe). Only a private folder and a file of this user's that no one else can write are
    used (UnsafeFolder otherwise)."""
    folder = _folder()
    library = folder / _library_name(compiler)
    if private_file_exists(library):
        return library
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        partial = Path(tmp) / library.name
        command = [compiler, *_FLAGS, f"-I{jax.ffi.include_dir()}", str(SOURCE), "-o", str(partial)]
        done = subprocess.run(command, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(command)} failed:\n{done.stderr[-2000:]}")
        os.chmod(partial, 0o700)  # whatever the umask: no one else may write it
        os.replace(partial, library)
    return library


def prebuild() -> Path | None:
    """Build the library now if this machine has none yet (one line on stderr when it
    does), so that no run pays for the build; the built library, or None. Never raises and
    never loads it: where the build fails or is refused, `available()` says why and warns at
    first use. Skipped with RLCART_NATIVE set to anything but 1."""
    compiler = _compiler()
    if os.environ.get("RLCART_NATIVE", "1") != "1" or compiler is None:
        return None
    try:
        library = _folder() / _library_name(compiler)
        if private_file_exists(library):
            return library
        print(f"rlcart.native: building {SOURCE.name} once for this machine", file=sys.stderr)
        return _build(compiler)
    except (OSError, RuntimeError):
        return None


@functools.cache
def _load() -> tuple[bool, str]:
    setting = os.environ.get("RLCART_NATIVE", "1")
    if setting not in ("0", "1"):
        raise ValueError(f"RLCART_NATIVE={setting!r} is invalid; expected 0 (off) or 1 (on)")
    if setting == "0":
        return False, "RLCART_NATIVE=0 is set"
    compiler = _compiler()
    if compiler is None:
        return False, "no C++ compiler found (set CXX, or install g++)"
    try:
        library = ctypes.cdll.LoadLibrary(str(_build(compiler)))
    except UnsafeFolder as err:
        reason = f"refused to build or load {SOURCE.name}'s library: {err}"
    except (OSError, RuntimeError) as err:
        reason = f"building {SOURCE.name} failed: {err}"
    else:
        jax.ffi.register_ffi_target(
            TARGET, jax.ffi.pycapsule(library.RlcartCartpoleStep), platform="cpu"
        )
        return True, ""
    warnings.warn(f"rlcart.native: {reason}; VecEnv runs the JAX step", stacklevel=2)
    return False, reason


def available() -> bool:
    """Whether the native step is built and registered (building it on the first call)."""
    return _load()[0]


def unavailable_reason() -> str:
    """Why `available()` is False ("" when it is True)."""
    return _load()[1]


# --- the step -----------------------------------------------------------------------------

# Optional physics terms the kernel leaves out: it runs only when each is None.
_OPTIONAL = (
    "pole_inertia",
    "pole_tilt",
    "cart_friction",
    "cart_damping",
    "pole_friction",
    "track_stiffness",
    "limit_invweight",  # the slider limit (all limit_* set together)
)
_FLOAT_FIELDS = (
    "gravity",
    "cart_mass",
    "pole_mass",
    "pole_half_length",
    "force_max",
    "dt",
    "x_limit",
    "theta_limit",
)


def supports(task: Task, params, state, action_dtype) -> bool:
    """Whether the kernel computes this step: CartPole-v1's task functions, Euler or
    semi-implicit Euler, no optional physics term, float32 state and parameters, an
    integer action; `state` is the env state (another system's params and state are not
    read). (Whether it is built is `available()`.)"""
    v1 = CARTPOLE_V1
    same_task = all(
        getattr(task, f) is getattr(v1, f)
        for f in ("force", "observation", "reward", "terminated", "sample_start")
    )
    return (
        same_task
        and params.integrator in ("euler", "semi_implicit")
        and all(getattr(params, name) is None for name in _OPTIONAL)
        and jnp.dtype(state.x.dtype) == jnp.float32
        and jnp.issubdtype(action_dtype, jnp.integer)
        and all(jnp.result_type(getattr(params, f)) == jnp.float32 for f in _FLOAT_FIELDS)
    )


def _param_rows(params: CartPoleParams) -> jax.Array:
    """[10] (shared) or [n, 10] (per env): the constants in the kernel's order, combined
    exactly as `rlcart.systems.cartpole.accelerations` and its Euler step combine them."""
    values = [
        params.gravity,
        params.cart_mass + params.pole_mass,
        params.pole_mass * params.pole_half_length,
        params.pole_half_length,
        params.pole_mass,
        inertia_factor(params),
        params.force_max,
        params.dt / params.substeps,
        params.x_limit,
        params.theta_limit,
    ]
    values = [jnp.asarray(v, jnp.float32) for v in values]
    shape = jnp.broadcast_shapes(*(v.shape for v in values))
    return jnp.stack([jnp.broadcast_to(v, shape) for v in values], axis=-1)


def cartpole_step(
    env,
    start,
    start_used,
    starts_drawn,
    key_words,
    action,
    params: CartPoleParams,
    instance: int = 0,
):
    """The kernel's auto-resetting step of n envs (arguments as `VecState`'s fields, the
    start-stream keys as their [n, 2] words, `action` [n] integers). Returns (obs [n, 4],
    env (a CartPoleEnvState), start (a CartPoleState), start_used, starts_drawn, reward,
    terminated, truncated, final_obs [n, 4], sums [2]): `sums` is the reward summed over the
    n envs and the count of episodes that ended (terminated or truncated), as float32
    (exact counts below 2**24 envs); under `vmap`, one pair per batch element.

    `instance` tells apart copies of the call in one program; the kernel ignores it. XLA's
    CPU runtime keeps one pool of call frames, under a lock, per call in the program,
    shared by every device that runs it, so devices that step at once through the same
    call wait on each other; `VecEnv.rollout` gives each device its own copy."""
    n = env.x.shape[0]
    f32 = lambda shape=(n,): jax.ShapeDtypeStruct(shape, jnp.float32)
    i32 = jax.ShapeDtypeStruct((n,), jnp.int32)
    pred = jax.ShapeDtypeStruct((n,), jnp.bool_)
    call = jax.ffi.ffi_call(
        TARGET,
        (f32((n, 4)), f32(), f32(), f32(), f32(), i32, f32(), f32(), f32(), f32(), pred, i32)
        + (f32(), pred, pred, f32((n, 4)), f32((2,))),
        vmap_method="broadcast_all",
        # The env and buffer fields are updated in place (inputs 0-10 are outputs 1-11).
        input_output_aliases={i: i + 1 for i in range(11)},
    )
    action = jnp.clip(action, 0, 1).astype(jnp.int32)  # as cartpole_v1's force clips it
    out = call(
        env.x,
        env.x_dot,
        env.theta,
        env.theta_dot,
        env.time,
        start.x,
        start.x_dot,
        start.theta,
        start.theta_dot,
        start_used,
        starts_drawn,
        key_words,
        action,
        _param_rows(params),
        substeps=params.substeps,
        semi_implicit=params.integrator == "semi_implicit",
        max_steps=params.max_steps,
        start_low=np.float32(-GYMNASIUM_START),
        start_high=np.float32(GYMNASIUM_START),
        instance=np.int64(instance),
    )
    return (out[0], CartPoleEnvState(*out[1:6]), CartPoleState(*out[6:10]), *out[10:])


def main() -> None:
    """Build now (make setup) and say where the library is, or why the JAX step runs."""
    built = prebuild()
    if built is not None and available():
        print(f"rlcart.native: {built}")
    else:
        print(f"rlcart.native: not available ({unavailable_reason()}); VecEnv runs the JAX step")
