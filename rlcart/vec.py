"""The batched fast path: N envs stepped as one vectorised computation.

`jax.vmap(env.step)` needs one PRNG key per env per step, and drawing those caps a rollout's
speed whatever the physics costs (`bench/sim_throughput.py` measures it). `VecEnv` instead
keeps, for every env, its next start state drawn in advance. A resetting env takes its buffered
start; only on a step where some env would need a second start before its buffer was
refilled are new starts drawn, for every env whose buffer was used, all at once. Steps on
which the buffers suffice pay for no random numbers; with episodes of L steps the refill
runs about once every L steps.

Env i's k-th start is drawn from `fold_in(key_i, k)`, where `key_i` is a start-stream key
(`rlcart.streams.COUNTER`, a counter-based generator of a few fused integer operations per
word) made from `fold_in(key, i)` of the key given to `reset`: every reset gets its own
independent start, and the starts do not depend on when the refills happen, on the batch
size around env i, or on how many devices share the batch. The counter streams are cheap
enough that the speed hardly depends on the episode lengths (docs/throughput.md).

With `devices="all"` (or a count) the batch is split across devices with `shard_map` on a
one-axis mesh ("envs"); each device steps its own envs with no communication, and whatever
the caller computes from the sharded results (a mean return, its gradient) is reduced
across devices by XLA inside the same jit. A sum over envs taken on every step of a
`lax.scan` around `step` (a summed reward, a count of finished episodes) makes the devices
meet on every step, which costs more than the step; `rollout` runs the whole loop on each
device and combines such per-step sums once, at the end. "all" means every device of
every process once `jax.distributed.initialize` has run. On a CPU, call
`rlcart.use_cpu_cores()` before JAX starts to get one device per core and XLA's
multi-output fusion, which keeps each device's step on its own core.

On a CPU, the step of Gymnasium's CartPole-v1 (integer actions, Euler or semi-implicit
Euler, no optional physics term, float32) is one C++ kernel per device (`rlcart.native`,
built on first use; `native=False` or RLCART_NATIVE=0 turns it off) instead of XLA's
twenty-odd. It computes the same float32 operations, draws a reset's start from the same
stream only for an env whose buffered start is taken (a cost per reset, not per batch),
and differentiates as the JAX step does (a `custom_jvp` whose rule is the JAX step).

Parameters may be shared (scalar leaves) or per env (leaves with a leading [N] axis, e.g.
from `rlcart.randomize`).
"""

from __future__ import annotations

import dataclasses
import functools
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import Mesh, PartitionSpec

from rlcart import native
from rlcart.env import Env, EnvState, auto_reset, select
from rlcart.streams import COUNTER
from rlcart.systems import Params
from rlcart.tasks import make

_AXIS = "envs"


@struct.dataclass
class VecState:
    """The state of N envs. `env` fields are [N]. `start` [N] holds each env's next start
    (its start number `starts_drawn - 1`), unused while `start_used` [N] is False;
    `env_keys` [N] are the per-env start-stream keys (`rlcart.streams.COUNTER`)."""

    env: EnvState  # the system's env state (`Task.system.state_cls`)
    start: Any  # its physical state (what `Task.sample_start` draws)
    start_used: jax.Array
    starts_drawn: jax.Array
    env_keys: jax.Array


def params_axes(params: Params):
    """vmap in_axes for `params`: 0 for per-env leaves (ndim >= 1), None for shared ones."""
    return jax.tree.map(lambda leaf: 0 if jnp.ndim(leaf) > 0 else None, params)


def device_count(devices: int | str | None) -> int:
    """How many devices `devices` (None: one; "all": every device, across processes; or a
    count) means here; ValueError for anything else."""
    available = jax.device_count()
    if devices is None:
        return 1
    if devices == "all":
        return available
    if isinstance(devices, int) and not isinstance(devices, bool) and 1 <= devices <= available:
        if jax.process_count() > 1 and devices != available:
            raise ValueError(
                f"devices={devices!r} is invalid with {jax.process_count()} processes; "
                "expected 'all' (each process must hold part of the batch)"
            )
        return devices
    raise ValueError(
        f"devices={devices!r} is invalid; expected None, 'all' or an integer in "
        f"1..{available} (devices: {available})"
    )


def env_mesh(count: int) -> Mesh:
    """The one-axis mesh ("envs") of the first `count` devices that batches are split on."""
    return Mesh(np.array(jax.devices()[:count]), (_AXIS,))


# XLA's CPU backend fuses a step into many small loops and, by default, splits each large
# one across the process's threads. Multi-output fusion merges loops that share inputs, and
# a multi-output loop is never split, so each device runs its envs on its own core
# (docs/throughput.md). It changes where XLA fuses, not what is
# computed, up to float rounding (the order of operations inside a fused loop may differ).
_FUSION_OPTION = "xla_cpu_use_multi_output_fusion"


def with_backend_option(flags: str, option: str) -> str:
    """`flags` (an XLA_FLAGS string) with `option` added to --xla_backend_extra_options,
    merged into an existing list rather than replacing it."""
    parts = flags.split()
    for i, part in enumerate(parts):
        name, _, value = part.partition("=")
        if name == "--xla_backend_extra_options":
            if option not in [item.partition("=")[0] for item in value.split(",") if item]:
                parts[i] = f"{name}={value},{option}" if value else f"{name}={option}"
            return " ".join(parts)
    return " ".join([*parts, f"--xla_backend_extra_options={option}"])


def use_cpu_cores(count: int | None = None, *, multi_output_fusion: bool = True) -> int:
    """Expose `count` (default: all) CPU cores as separate JAX devices, so that
    `VecEnv(..., devices="all")` steps one slice of the batch per core, and (unless
    `multi_output_fusion=False`) turn on XLA's CPU multi-output fusion for the process.
    Must run before JAX initialises its backend (before the first array is created);
    returns the count. Both settings concern only the CPU backend.
    """
    count = count or os.cpu_count() or 1
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except RuntimeError as err:
        raise RuntimeError(
            "rlcart.use_cpu_cores() must be called before JAX creates its first array"
        ) from err
    if multi_output_fusion:  # read when the backend starts, so still in time here
        os.environ["XLA_FLAGS"] = with_backend_option(
            os.environ.get("XLA_FLAGS", ""), _FUSION_OPTION
        )
    return count


def _exact_count(dtype, n: int) -> bool:
    """Whether a float `dtype` holds every count from 0 to `n` exactly."""
    return n <= 2 ** (jnp.finfo(dtype).nmant + 1)


@dataclasses.dataclass(frozen=True)
class VecEnv:
    """`num_envs` copies of `env` with auto-reset, optionally split across `devices`
    (None: the default device; "all": every local device; or a count). `native`: on a
    CPU, step the cases `rlcart.native` covers (CartPole-v1 with integer actions) with its
    one-kernel step; False: always XLA's compilation of the JAX step."""

    env: Env
    num_envs: int
    devices: int | str | None = None
    native: bool = True

    def __post_init__(self):
        if not isinstance(self.native, bool):
            raise ValueError(f"native={self.native!r} is invalid; expected True or False")
        if not isinstance(self.num_envs, int) or self.num_envs < 1:
            raise ValueError(f"num_envs={self.num_envs!r} is invalid; expected an integer >= 1")
        count = self.device_count
        if self.num_envs % count:
            raise ValueError(
                f"num_envs={self.num_envs} does not divide into devices={self.devices!r} "
                f"({count} devices); use a multiple of {count}"
            )

    @property
    def device_count(self) -> int:
        return device_count(self.devices)

    # --- one device's envs --------------------------------------------------------------

    def _vmap(self, fn, params, *args):
        axes = (0,) * len(args) + (params_axes(params),)
        return jax.vmap(fn, in_axes=axes)(*args, params)

    def _draw(self, env_keys, count, params):
        """Each env's start number `count` [n] from its own key."""
        keys = jax.vmap(jax.random.fold_in)(env_keys, count)
        return self._vmap(self.env.task.sample_start, params, keys)

    def _local_reset(self, env_keys, params):
        n = env_keys.shape[0]
        first = self._draw(env_keys, jnp.zeros(n, jnp.int32), params)
        state = VecState(
            env=self.env.system.state_cls.from_physics(first),
            start=self._draw(env_keys, jnp.ones(n, jnp.int32), params),
            start_used=jnp.zeros(n, bool),
            starts_drawn=jnp.full(n, 2, jnp.int32),
            env_keys=env_keys,
        )
        return self.observation(state.env), state

    def _refill(self, state: VecState, params) -> VecState:
        """Draw the next start for every env whose buffered start was used."""
        fresh = self._draw(state.env_keys, state.starts_drawn, params)
        used = state.start_used
        return state.replace(
            start=select(used, fresh, state.start),
            start_used=jnp.zeros_like(used),
            starts_drawn=state.starts_drawn + used,
        )

    def _local_step(self, state: VecState, action, params, instance: int = 0, sums=False):
        """One step of this device's envs. With `sums`, `info["step_sums"]` [2] is the
        reward summed over them and the count of episodes that ended, in `reward`'s float
        type (`rollout` uses it where `_exact_count` holds)."""
        if self._native_applies(state, jnp.result_type(action), params):
            return self._native_step(state, action, params, instance, sums)
        return self._jax_step(state, action, params, sums)

    def _native_applies(self, state: VecState, action_dtype, params) -> bool:
        return (
            self.native
            and native.supports(self.env.task, params, state.env, action_dtype)
            and native.available()
        )

    def _native_step(self, state: VecState, action, params, instance: int = 0, sums=False):
        """`rlcart.native`'s kernel on a CPU (XLA's compilation of `_jax_step` elsewhere),
        with `_jax_step`'s derivatives: the kernel computes the same function. `instance`:
        which copy of the kernel's call this is (`native.cartpole_step`). The kernel also
        sums the step over the envs, saving `rollout` XLA's reductions per step."""
        jax_step = functools.partial(self._jax_step, sums=sums)

        def on_cpu(state, action, params):
            out = native.cartpole_step(
                state.env,
                state.start,
                state.start_used,
                state.starts_drawn,
                jax.random.key_data(state.env_keys),
                action,
                params,
                instance,
            )
            obs, env, start, used, drawn, reward, terminated, truncated, final_obs, step_sums = out
            state = VecState(env, start, used, drawn, state.env_keys)
            info = {"final_obs": final_obs} | ({"step_sums": step_sums} if sums else {})
            return obs, state, reward, terminated, truncated, info

        @jax.custom_jvp
        def step(state, action, params):
            return jax.lax.platform_dependent(state, action, params, cpu=on_cpu, default=jax_step)

        @step.defjvp
        def _step_jvp(primals, tangents):
            return jax.jvp(jax_step, primals, tangents)

        return step(state, action, params)

    def _local_restart(self, state: VecState, mask, params):
        """The envs in `mask` [n] take their next start, the others keep their state."""
        # Only the start buffers pass through the `cond` (the env state does not), so the
        # step stays differentiable in reverse mode and a step with no refill copies little.
        buffers = state.replace(env=None)
        buffers = jax.lax.cond(
            jnp.any(mask & state.start_used),
            lambda b: self._refill(b, params),
            lambda b: b,
            buffers,
        )
        fresh = self.env.system.state_cls.from_physics(buffers.start)
        obs, env = auto_reset(mask, fresh, state.env, self.observation)
        return obs, buffers.replace(env=env, start_used=buffers.start_used | mask)

    def _jax_step(self, state: VecState, action, params, sums=False):
        next_state, reward, terminated, truncated = self._vmap(
            self.env.transition, params, state.env, action
        )
        done = terminated | truncated
        obs, state = self._local_restart(state.replace(env=next_state), done, params)
        info = {"final_obs": self.observation(next_state)}
        if sums:  # both in one reduction of [2, n]
            info["step_sums"] = jnp.stack([reward, done.astype(reward.dtype)]).sum(1)
        return obs, state, reward, terminated, truncated, info

    # --- the public, possibly sharded, API ----------------------------------------------

    def _sharded(self, fn, in_specs, out_specs):
        if self.device_count == 1:
            return fn
        mesh = env_mesh(self.device_count)
        return jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False)

    def _params_spec(self, params):
        return jax.tree.map(
            lambda a: PartitionSpec(_AXIS) if a == 0 else PartitionSpec(), params_axes(params)
        )

    def reset(self, key: jax.Array, params: Params) -> tuple[jax.Array, VecState]:
        """(obs [N, obs_size], state) for N fresh episodes; later resets also draw from
        `key` (env i's k-th start from fold_in(key_i, k), key_i the COUNTER key made from
        fold_in(key, i))."""
        keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(self.num_envs))
        return self.reset_streams(keys, params)

    def reset_streams(self, keys: jax.Array, params: Params) -> tuple[jax.Array, VecState]:
        """`reset` with env i's stream made from its own key `keys[i]` ([N] PRNG keys of any
        impl: their first two words make the COUNTER key), e.g. one per seed."""
        self.env.check_params(params, (self.num_envs,))
        words = jax.random.key_data(keys).reshape(self.num_envs, -1)[:, :2]
        env_keys = jax.random.wrap_key_data(words, impl=COUNTER)
        spec = PartitionSpec(_AXIS)
        reset = self._sharded(self._local_reset, (spec, self._params_spec(params)), spec)
        return reset(env_keys, params)

    def step(self, key: jax.Array, state: VecState, action: jax.Array, params: Params):
        """(obs, state, reward, terminated, truncated, info) for all N envs, each [N, ...],
        auto-resetting the finished ones. `key` is accepted for gymnax's signature; the
        starts come from the key given to `reset`, so they never depend on batching."""
        del key
        self.env.check_action(action, (self.num_envs,))
        self.env.check_params(params, (self.num_envs,))
        spec = PartitionSpec(_AXIS)
        step = self._sharded(self._local_step, (spec, spec, self._params_spec(params)), spec)
        return step(state, action, params)

    def restart(self, state: VecState, mask: jax.Array, params: Params):
        """(obs, state) with the envs in `mask` [N] bool at their next start (the auto-reset
        of `step`, for the envs the caller chooses) and the others as they were: e.g. for
        a reset of some envs, or a step whose finished envs restart on the next call."""
        self.env.check_params(params, (self.num_envs,))
        spec = PartitionSpec(_AXIS)
        restart = self._sharded(self._local_restart, (spec, spec, self._params_spec(params)), spec)
        return restart(state, mask, params)

    def rollout(self, policy, obs, state: VecState, params: Params, steps: int):
        """`steps` auto-resetting steps of `policy` (obs [n, obs_size] -> actions [n], env
        by env: it sees one device's slice of the batch) from (obs, state), the whole
        `lax.scan` inside one `shard_map`, so the devices meet once, after the loop.

        Returns (obs, state, sums) with `sums["reward"]` [steps] the reward summed over all
        N envs at each step and `sums["episodes"]` [steps] the episodes that ended (terminated
        or truncated) at each step: each device sums its envs, and the per-device sums are
        added once at the end. A scan around `step` that sums over envs every step gives
        the same numbers (to float rounding) but costs a cross-device reduction per step."""
        if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
            raise ValueError(f"steps={steps!r} is invalid; expected an integer >= 1")
        self.env.check_params(params, (self.num_envs,))
        many = self.device_count > 1

        def local(obs, state, params):
            # Both sums as one [2] array and one write per step where a float count is
            # exact (from the native kernel, or one reduction of [2, n]): on a CPU a loop
            # body of at most 8 kernels runs in order on its device's thread, where a
            # longer one is scheduled across the thread pool that all the devices share
            # (docs/throughput.md).
            def loop(instance, obs, state, params):
                def body(carry, _):
                    obs, state = carry
                    action = policy(obs)
                    self.env.check_action(action, (obs.shape[0],))  # one device's slice
                    out = self._local_step(state, action, params, instance, sums=True)
                    obs, state, reward, term, trunc, info = out
                    if _exact_count(reward.dtype, reward.shape[0]):
                        return (obs, state), info["step_sums"]
                    ended = term | trunc
                    return (obs, state), (reward.sum(), ended.sum(dtype=jnp.int32))

                return jax.lax.scan(body, (obs, state), None, steps)

            action_dtype = jax.eval_shape(policy, obs).dtype
            if many and self._native_applies(state, action_dtype, params):
                # On a CPU each device runs its own copy of the loop, with its own copy of
                # the kernel's call: XLA keeps one pool of call frames per call, under a
                # lock, and devices stepping through the same call wait on each other.
                copies = [functools.partial(loop, i) for i in range(self.device_count)]
                (obs, state), sums = jax.lax.platform_dependent(
                    obs,
                    state,
                    params,
                    cpu=lambda *a: jax.lax.switch(jax.lax.axis_index(_AXIS), copies, *a),
                    default=functools.partial(loop, 0),
                )
            else:
                (obs, state), sums = loop(0, obs, state, params)
            reward, episodes = sums if isinstance(sums, tuple) else (sums[:, 0], sums[:, 1])
            episodes = episodes.astype(jnp.int32)
            if many:  # one reduction of the [steps] sums, after the loop
                reward, episodes = jax.lax.psum((reward, episodes), _AXIS)
            return obs, state, {"reward": reward, "episodes": episodes}

        spec = PartitionSpec(_AXIS)
        run = self._sharded(
            local,
            (spec, spec, self._params_spec(params)),
            (spec, spec, {"reward": PartitionSpec(), "episodes": PartitionSpec()}),
        )
        return run(obs, state, params)

    def transition(self, state: EnvState, action: jax.Array, params: Params):
        """N steps with no reset: (next_state, reward, terminated, truncated), each [N]."""
        self.env.check_action(action, (self.num_envs,))
        self.env.check_params(params, (self.num_envs,))
        return self._vmap(self.env.transition, params, state, action)

    def observation(self, state: EnvState) -> jax.Array:
        """[N, obs_size] observations of N env states."""
        return jax.vmap(self.env.observation)(state)

    def force(self, action: jax.Array, params: Params) -> jax.Array:
        """[N] forces in newtons of the actions for N envs ([N] or [N, 1])."""
        return self._vmap(self.env.force, params, action)


def make_vec(name: str, num_envs: int, params: Params | None = None, *, devices=None, **overrides):
    """(VecEnv, params) for task `name`: `rlcart.make` batched over `num_envs` envs."""
    env, params = make(name, params, **overrides)
    return VecEnv(env, num_envs, devices), params
