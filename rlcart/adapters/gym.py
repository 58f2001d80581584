"""Gymnasium adapters: rlcart's tasks as a `gymnasium.Env` and a `gymnasium.vector.VectorEnv`.

    import rlcart.adapters.gym  # registers the ids below with Gymnasium
    env = gymnasium.make("rlcart/CartPole-v1")                   # GymEnv
    env = gymnasium.make("rlcart/Balance-v0", pole_mass=0.2)      # parameter overrides
    envs = gymnasium.make_vec("rlcart/CartPole-v1", num_envs=64)  # GymVectorEnv

| id                                 | task                          | observation    |
|------------------------------------|-------------------------------|----------------|
| `rlcart/CartPole-v1`               | `cartpole_v1`                 | x, x_dot, theta, theta_dot |
| `rlcart/Balance-v0`                | `balance`                     | the same       |
| `rlcart/SwingUp-v0`                | `swingup`                     | x, x_dot, sin, cos, w |
| `rlcart/InvertedPendulum-v5`       | `inverted_pendulum_v5`        | x, theta, x_dot, theta_dot |
| `rlcart/InvertedDoublePendulum-v5` | `inverted_double_pendulum_v5` | MuJoCo's 9     |
| `rlcart/DoubleSwingUp-v0`          | `double_swingup`              | MuJoCo's 9     |

CartPole-v1's action space is Discrete(2), every other's Box(-1, 1, (1,), float32) (the
double pendulum's times the gear, 500 N); the double pendulum's observation is MuJoCo's 9:
x, the hinges' sines and cosines, the velocities, the limit force (w is theta_dot).
Every task has an id (`Task.gym_id`, else `rlcart/<name>`), plugged-in tasks too.

Importing this module registers the ids (`register_gymnasium_envs`, idempotent), and so
does `import rlcart` when gymnasium is already imported. Gymnasium's module syntax,
`gymnasium.make("rlcart.adapters.gym:rlcart/CartPole-v1")`, imports this module first.

`GymEnv` takes one jitted transition per `step`. Its `reset` draws the start from
Gymnasium's `self.np_random`: tasks with a `host_start` (cartpole_v1 and balance: Gymnasium
CartPole's start distribution) draw it on the host exactly as `CartPoleEnv.reset` does, so
`rlcart/CartPole-v1` reproduces Gymnasium's `CartPole-v1` for the same seed and actions (to
round-off with x64 enabled; float32 by default). Other tasks draw a JAX key from
`np_random` and use the task's sampler. Observation spaces are bounded by `Task.obs_high`.

`GymVectorEnv` steps all N envs with one jitted, vmapped step, autoresetting in any of
Gymnasium's modes (`NEXT_STEP` by default, as Gymnasium's own vector envs; `SAME_STEP`,
the functional env's own; `DISABLED`; see the class).

Episodes end as Gymnasium defines: `terminated` when the task's termination holds,
`truncated` when `params.max_steps` steps have been taken (500 for CartPole-v1, the step
at which Gymnasium's TimeLimit truncates). The env truncates itself, so the ids register
no `max_episode_steps`: change the length with `max_steps=...`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import logger, spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from rlcart import tasks as tasks_lib
from rlcart.env import Env, EnvState, Task, select
from rlcart.spaces import observation_high
from rlcart.systems import Params
from rlcart.tasks import get_task, make, registered
from rlcart.vec import VecEnv, VecState

# Every registered task's Gymnasium id (`Task.gym_id`) -> the task's name, kept up to
# date as tasks are registered (built in, imported or through entry points).
ENV_IDS: dict[str, str] = {}
RENDER_MODES = ("rgb_array",)
_SEED_LIMIT = 2**32


def _register_with_gymnasium(task: Task) -> bool:
    """Register `task`'s id with Gymnasium (`make` and `make_vec`) unless it is there."""
    env_id = task.gym_id
    ENV_IDS[env_id] = task.name
    if env_id in gymnasium.registry:
        return False
    # Gymnasium's reward_threshold is the mean return that solves the env (where the
    # return alone decides it).
    solved_return = len(task.solved) == 1 and task.solved[0][0] == "return_mean"
    gymnasium.register(
        id=env_id,
        entry_point="rlcart.adapters.gym:GymEnv",
        vector_entry_point="rlcart.adapters.gym:GymVectorEnv",
        kwargs={"task": task.name},
        reward_threshold=task.solved[0][1] if solved_return else None,
    )
    return True


def register_gymnasium_envs() -> tuple[str, ...]:
    """Register every registered task's id with Gymnasium (`make` and `make_vec`); ids
    already in `gymnasium.registry` are left alone. Returns the ids this call registered.
    Tasks registered later get theirs as they are registered."""
    tasks = [get_task(name) for name in registered()]
    added = tuple(task.gym_id for task in tasks if _register_with_gymnasium(task))
    tasks_lib.on_register(_register_with_gymnasium)
    return added


# --- spaces ---------------------------------------------------------------------------


def observation_space(task: Task, params: Params) -> spaces.Box:
    """Box [obs_size] float32, symmetric: `task.obs_high(params)`, unbounded (inf) where the
    task sets no bound (every component when `obs_high` is None)."""
    high = observation_high(task, params)
    return spaces.Box(-high, high, dtype=np.float32)


def action_space(task: Task) -> spaces.Space:
    """Discrete(num_actions) for a discrete task, else Box(-1, 1, (1,), float32)."""
    if task.num_actions > 0:
        return spaces.Discrete(task.num_actions)
    return spaces.Box(-1.0, 1.0, (1,), np.float32)


def _short(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"array({np.array2string(value, threshold=8)}, dtype={value.dtype})"
    return repr(value)


def as_action(space: spaces.Space, action: Any) -> np.ndarray:
    """`action` as the array the jitted step takes: int32 for Discrete/MultiDiscrete spaces
    (shape () or [N]), float32 for Box spaces ([1] or [N, 1]). A Box action of any real
    dtype is accepted if its float32 value is in the space. ValueError if it is not in
    `space`."""
    if isinstance(space, (spaces.Discrete, spaces.MultiDiscrete)):
        if space.contains(action):
            return np.asarray(action, np.int32)
    elif np.asarray(action).dtype.kind in "biuf":
        cast = np.asarray(action, np.float32)
        if space.contains(cast):
            return cast
    raise ValueError(f"action {_short(action)} is not in the action space {space}")


# --- jitted functions, compiled once per task and parameter structure -----------------
#
# A jitted call costs a few microseconds per argument buffer, more than the cart-pole step
# itself, so the adapters pass the state and the parameters packed: the physical state as
# one [4] (or [N, 4]) array and every float field of the parameters stacked in one [k] (or
# [N, k]) array, and each step returns one array to copy to the host.


def _flatten_params(params: Params) -> tuple[jax.Array, Any]:
    """(values, treedef): the leaves of `params` as floats stacked on the last axis, [k], or
    [N, k] when some leaf is per env [N]; `_unflatten_params` inverts it inside `jit`."""
    leaves, treedef = jax.tree.flatten(params)
    leaves = [jnp.asarray(leaf, float) for leaf in leaves]
    shape = jnp.broadcast_shapes(*(leaf.shape for leaf in leaves))
    return jnp.stack([jnp.broadcast_to(leaf, shape) for leaf in leaves], axis=-1), treedef


def _unflatten_params(values: jax.Array, treedef: Any) -> Params:
    """The parameters from one env's `values` [k]."""
    return jax.tree.unflatten(treedef, [values[..., i] for i in range(values.shape[-1])])


@dataclasses.dataclass(frozen=True)
class _Packing:
    """A task's env state as ([..., k] floats, [...] step counts): the fields other than
    `time`, each flattened per env, in the state class's field order (the cart-pole's is
    its state vector [x, x_dot, theta, theta_dot], as a `host_start` draws it)."""

    state_cls: type
    fields: tuple[tuple[str, tuple[int, ...]], ...]  # (name, one env's shape)

    @classmethod
    def of(cls, env: Env) -> _Packing:
        _, one = jax.eval_shape(env.reset, jax.random.key(0), env.task.default_params)
        names = [f.name for f in dataclasses.fields(one) if f.name != "time"]
        return cls(type(one), tuple((name, getattr(one, name).shape) for name in names))

    def pack(self, state) -> jax.Array:
        batch = jnp.shape(state.time)
        parts = [jnp.reshape(getattr(state, name), batch + (-1,)) for name, _ in self.fields]
        return jnp.concatenate(parts, axis=-1)

    def unpack(self, x: jax.Array, time: jax.Array):
        out, start = {}, 0
        for name, shape in self.fields:
            size = math.prod(shape)
            out[name] = x[..., start : start + size].reshape(x.shape[:-1] + shape)
            start += size
        return self.state_cls(**out, time=time)


class _SingleFns(NamedTuple):
    packing: _Packing
    start: Callable  # (x, values [k]) -> obs [obs_size]; x: the packed state (_Packing)
    reset: Callable  # (key, values) -> (obs, x, time)
    # (x, time, action, values) -> (x, time, [obs..., reward, terminated, truncated, force])
    step: Callable


_CACHE: dict[tuple, tuple[Task, NamedTuple]] = {}


def _cached(build: Callable[[Env, Any], NamedTuple], env: Env, arg: Any) -> NamedTuple:
    """`build(env, arg)`, once per task object and `arg` (the parameters' structure, the
    number of envs): new envs of a task reuse its compiled steps."""
    key = (build.__name__, id(env.task), arg)
    entry = _CACHE.get(key)
    if entry is None or entry[0] is not env.task:
        entry = _CACHE[key] = (env.task, build(env, arg))
    return entry[1]


def _single_fns(env: Env, treedef: Any) -> _SingleFns:
    packing = _Packing.of(env)

    def start(x, values):
        del values
        return env.observation(packing.unpack(x, jnp.int32(0)))

    def reset(key, values):
        obs, state = env.reset(key, _unflatten_params(values, treedef))
        return obs, packing.pack(state), state.time

    def step(x, time, action, values):
        params = _unflatten_params(values, treedef)
        state, reward, terminated, truncated = env.transition(
            packing.unpack(x, time), action, params
        )
        force = env.force(action, params)
        obs = env.observation(state)
        rest = jnp.stack([reward, terminated, truncated, force]).astype(obs.dtype)
        return packing.pack(state), state.time, jnp.concatenate([obs, rest])

    return _SingleFns(packing, jax.jit(start), jax.jit(reset), jax.jit(step))


class _VecFns(NamedTuple):
    """A `VecEnv`'s jitted calls, as the vector env's modes use them. The parameters enter
    as their float leaves stacked in `values` ([k] shared, [N, k] per env) and each step's
    results leave as one [N, 2 obs_size + 4] array (obs, final obs, reward, terminated,
    truncated, force): one transfer each way, not one per leaf, which is most of a small
    batch's time."""

    reset: Callable  # (key data [N, 2], values) -> (obs, VecState): one stream per env
    restart: Callable  # (state, mask [N], values) -> (obs, state): `VecEnv.restart`
    step: Callable  # (state, actions, values) -> (state, out): SAME_STEP, `VecEnv.step`
    # (state, actions, values, restart [N]) -> the same: the envs in `restart` start their
    # next episode instead of stepping (reward 0, flags False), the others step with no
    # reset (NEXT_STEP; DISABLED: restart all False)
    step_next: Callable
    observe: Callable  # (env state) -> obs [N, obs_size]


def _vec_fns(env: Env, shape: tuple[int, Any]) -> _VecFns:
    num_envs, treedef = shape
    venv = VecEnv(env, num_envs)

    def packed(obs, final_obs, reward, term, trunc, force):
        rest = jnp.stack([reward, term, trunc, force], axis=-1).astype(obs.dtype)
        return jnp.concatenate([obs, final_obs, rest], axis=-1)

    def reset(key_data, values):
        params = _unflatten_params(values, treedef)
        return venv.reset_streams(jax.random.wrap_key_data(key_data), params)

    def restart(state, mask, values):
        return venv.restart(state, mask, _unflatten_params(values, treedef))

    def step(state, actions, values):
        params = _unflatten_params(values, treedef)
        obs, state, reward, term, trunc, info = venv.step(None, state, actions, params)
        force = venv.force(actions, params)
        return state, packed(obs, info["final_obs"], reward, term, trunc, force)

    def step_next(state, actions, values, restart):
        params = _unflatten_params(values, treedef)
        next_env, reward, term, trunc = venv.transition(state.env, actions, params)
        obs, state = venv.restart(state.replace(env=next_env), restart, params)
        force = jnp.where(restart, 0.0, venv.force(actions, params))
        live = ~restart
        return state, packed(obs, obs, reward * live, term & live, trunc & live, force)

    return _VecFns(*(jax.jit(f) for f in (reset, restart, step, step_next, venv.observation)))


def _render(params: Params, state: EnvState, force) -> np.ndarray:
    """[*batch, 400, 600, 3] uint8 frames of `state` under `force` (newtons, [*batch]),
    labelled with the step count."""
    # Imported here, not at the top: PIL is loaded only by envs that render.
    from rlcart.adapters.render import render

    return render(params, state, force=force)


def _check_render_mode(render_mode: str | None) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(
            f"render_mode={render_mode!r} is not supported; accepted render modes: None, "
            f"{', '.join(repr(m) for m in RENDER_MODES)}"
        )


def _check_no_options(options: dict | None) -> None:
    if options:
        raise ValueError(f"reset options are not supported; got {sorted(options)}")


# --- the single env ---------------------------------------------------------------------


class GymEnv(gymnasium.Env):
    """One rlcart task as a `gymnasium.Env`, one jitted transition per `step`.

    Args:
      task: the rlcart task name ("cartpole_v1", "balance", "swingup" or a registered one).
      render_mode: None or "rgb_array" (`render()` -> [400, 600, 3] uint8).
      params: base parameters (default: the task's); `**overrides` replace its fields, as
        in `rlcart.make` (ValueError naming an unknown field).

    Observations are [obs_size] float32 numpy arrays, rewards Python floats; `state` is the
    current `EnvState` of JAX scalars (float64 when x64 is enabled), None before `reset`.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 50}

    def __init__(
        self,
        task: str = "cartpole_v1",
        render_mode: str | None = None,
        params: Params | None = None,
        **overrides,
    ):
        _check_render_mode(render_mode)
        self.env, self.params = make(task, params, **overrides)
        self._values, treedef = _flatten_params(self.params)
        if self._values.ndim != 1:
            raise ValueError("GymEnv takes shared parameters; per-env ones need GymVectorEnv")
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / float(self.params.dt)}
        self.observation_space = observation_space(self.env.task, self.params)
        self.action_space = action_space(self.env.task)
        self._fns = _cached(_single_fns, self.env, treedef)
        self._x = self._time = None  # the packed state (_Packing) and step count, on the device
        self._force, self._ended = 0.0, False

    @property
    def state(self) -> EnvState | None:
        return None if self._x is None else self._fns.packing.unpack(self._x, self._time)

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        """(obs [obs_size] float32, {}) of a new episode; `seed` reseeds `np_random`."""
        _check_no_options(options)
        super().reset(seed=seed)
        host_start = self.env.task.host_start
        if host_start is not None:
            self._x, self._time = jnp.asarray(host_start(self.np_random, self.params)), jnp.int32(0)
            obs = self._fns.start(self._x, self._values)
        else:
            key = jax.random.key(int(self.np_random.integers(_SEED_LIMIT)))
            obs, self._x, self._time = self._fns.reset(key, self._values)
        self._force, self._ended = 0.0, False
        return np.array(obs, np.float32), {}

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict]:
        """(obs [obs_size] float32, reward, terminated, truncated, {}) after one step."""
        if self._x is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        action = as_action(self.action_space, action)
        if self._ended:
            logger.warn(
                "step() called after the episode ended (terminated or truncated); "
                "call reset(): the physics goes on but the episode is over"
            )
        self._x, self._time, out = self._fns.step(self._x, self._time, action, self._values)
        out, n = np.asarray(out), self.env.obs_size
        reward, terminated, truncated, self._force = out[n:].tolist()
        self._ended = bool(terminated or truncated)
        return out[:n].astype(np.float32), reward, bool(terminated), bool(truncated), {}

    def render(self) -> np.ndarray | None:
        """[400, 600, 3] uint8 frame of the current state (None without a render mode)."""
        if self.render_mode is None:
            logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self._x is None:
            raise gymnasium.error.ResetNeeded("call reset() before render()")
        return _render(self.params, self.state, self._force)


# --- the vector env ---------------------------------------------------------------------


def _check_seed(seed: Any, what: str) -> int | None:
    if seed is None:
        return None
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
        return int(seed)  # any size, as Gymnasium's np_random seeding accepts
    raise ValueError(f"{what}={seed!r} is invalid; expected None or an integer >= 0")


def _seed_keys(seeds: list[int]) -> jax.Array:
    """One PRNG key per non-negative integer seed of any size: key(its low 32 bits), then
    each further 32-bit word folded in (a seed below 2**32 is simply key(seed))."""
    words = [
        [(s >> (32 * j)) & 0xFFFFFFFF for j in range(max(1, -(-s.bit_length() // 32)))]
        for s in seeds
    ]
    width = max(len(w) for w in words)
    table = np.array([w + [0] * (width - len(w)) for w in words], np.uint32)
    count = np.array([len(w) for w in words])
    keys = jax.vmap(jax.random.key)(table[:, 0])
    for j in range(1, width):
        folded = jax.vmap(jax.random.fold_in)(keys, table[:, j])
        keys = jax.random.wrap_key_data(
            jnp.where((j < count)[:, None], jax.random.key_data(folded), jax.random.key_data(keys))
        )
    return keys


def _per_env_seeds(seed: int | Sequence[int | None] | None, num_envs: int) -> list[int | None]:
    """One seed (or None: not reseeded) per env: `seed` + i for an int, as SyncVectorEnv."""
    if seed is None:
        return [None] * num_envs
    if isinstance(seed, (int, np.integer)):
        _check_seed(seed, "seed")
        return [_check_seed(seed + i, f"seed + {i}") for i in range(num_envs)]
    seeds = list(seed)
    if len(seeds) != num_envs:
        raise ValueError(f"seed has {len(seeds)} entries; expected num_envs={num_envs}")
    return [_check_seed(s, f"seed[{i}]") for i, s in enumerate(seeds)]


def _final_infos(done: np.ndarray, final_obs: np.ndarray) -> dict:
    """SyncVectorEnv's SAME_STEP infos for the envs that finished (`done` [N] bool), from
    the observations the episodes ended on (`final_obs` [N, obs_size])."""
    if not done.any():
        return {}
    final = np.full(done.shape[0], None, dtype=object)
    index = np.flatnonzero(done)
    for i, row in zip(index.tolist(), final_obs[index].astype(np.float32), strict=True):
        final[i] = row
    return {"final_obs": final, "_final_obs": done, "final_info": {}, "_final_info": done.copy()}


class GymVectorEnv(VectorEnv):
    """`num_envs` copies of an rlcart task as a `gymnasium.vector.VectorEnv`: a host-side
    wrapper over `rlcart.VecEnv` (its jitted step, its start streams, its auto-reset:
    `VecEnv.step` for SAME_STEP, `VecEnv.restart` of the envs that ended for NEXT_STEP and
    for a masked reset), as Brax's and gymnax's wrappers sit over their functional envs.

    Autoreset (`autoreset_mode=`, as `gymnasium.make_vec` passes it; an `AutoresetMode` or
    its value): `NEXT_STEP` by default, as Gymnasium's own vector envs. An env that
    terminates or truncates returns that step's observation, reward and flags; on the next
    `step` its action is ignored and it starts a new episode, returning the new first
    observation with reward 0 and both flags False; `infos` is {}. `SAME_STEP` (the
    functional env's own) resets within the same `step`: the returned observation is the
    new episode's first, reward and flags the finished episode's last, and, as in
    Gymnasium's SyncVectorEnv in SAME_STEP mode, `infos` then holds "final_obs" (object
    array [N]: the [obs_size] float32 observation the episode ended on, None for envs that
    did not finish), "_final_obs" (bool [N] mask), "final_info" ({}) and "_final_info" ({}
    on a step where no env finished). `DISABLED` never resets in `step`: call
    `reset(options={"reset_mask": mask})` for the envs that ended (others keep going).

    Seeding: `reset(seed=s)` seeds env i with s + i (as SyncVectorEnv does);
    `reset(seed=[s_0, ..., s_{N-1}])` seeds each env, None leaving that env unseeded.
    Env i's start stream is `VecEnv`'s, made from key(s_i), so its k-th episode since its
    seed depends only on its own seed, not on N or on when it or other envs reset.
    `reset()` starts a new episode in every env from its own stream (random seeds, drawn
    from `np_random`, for envs never seeded). `state` is the N envs' env state (the task's
    system's class, [N] leaves), None before `reset`.

    Spaces: `single_observation_space` is `GymEnv`'s, `observation_space` it batched
    ([N, obs_size] float32); `single_action_space` Discrete(2) or Box(-1, 1, (1,)),
    `action_space` MultiDiscrete([2] * N) or Box(-1, 1, (N, 1)). Rewards are [N] float32,
    terminations and truncations [N] bool. Params may be per env (leaves [N], e.g. from
    `rlcart.randomize`); the observation bounds then cover every env.

    Render: with render_mode="rgb_array", `render()` returns a tuple of N frames
    [400, 600, 3] uint8.
    """

    metadata = {
        "render_modes": list(RENDER_MODES),
        "render_fps": 50,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        task: str = "cartpole_v1",
        render_mode: str | None = None,
        params: Params | None = None,
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **overrides,
    ):
        """As `GymEnv`; `max_episode_steps` (the name Gymnasium's vector envs take) is an
        alias of the `max_steps` override; `autoreset_mode` as the class says."""
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} is invalid; expected an integer >= 1")
        modes = {m.value: m for m in AutoresetMode}
        mode = autoreset_mode.value if isinstance(autoreset_mode, AutoresetMode) else autoreset_mode
        if mode not in modes:
            raise ValueError(
                f"autoreset_mode={autoreset_mode!r} is invalid; expected an AutoresetMode or "
                f"one of {', '.join(repr(m) for m in modes)}"
            )
        self.autoreset_mode = modes[mode]
        _check_render_mode(render_mode)
        if max_episode_steps is not None:
            overrides["max_steps"] = max_episode_steps
        self.env, self.params = make(task, params, **overrides)
        self.env.check_params(self.params, (num_envs,))
        self._values, treedef = _flatten_params(self.params)
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.metadata = {
            **type(self).metadata,
            "render_fps": 1.0 / float(np.max(self.params.dt)),
            "autoreset_mode": self.autoreset_mode,
        }
        self.single_observation_space = observation_space(self.env.task, self.params)
        self.single_action_space = action_space(self.env.task)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._fns = _cached(_vec_fns, self.env, (num_envs, treedef))
        self._vec: VecState | None = None  # VecEnv's state of the N envs
        self._force = np.zeros(num_envs)
        self._ended = np.zeros(num_envs, bool)  # envs whose episode ended on the last step

    @property
    def state(self) -> EnvState | None:
        return None if self._vec is None else self._vec.env

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict | None = None,
    ) -> tuple[np.ndarray, dict]:
        """(obs [N, obs_size] float32, {}) of N new episodes; see the class for `seed`.
        `options={"reset_mask": mask}` (bool [N]) resets only the envs in `mask` (their
        next episode, or their seeded one); the others keep their state and observation."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        _check_no_options(options)
        if mask is not None:
            mask = np.asarray(mask)
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(
                    f"options['reset_mask'] has shape {mask.shape} and dtype {mask.dtype}; "
                    f"expected bool [{self.num_envs}]"
                )
            if self._vec is None:
                raise gymnasium.error.ResetNeeded("call reset() before a reset with reset_mask")
        seeds = _per_env_seeds(seed, self.num_envs)
        if isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
        if self._vec is None:  # never reset: draw seeds for the unseeded envs
            seeds = [int(self.np_random.integers(_SEED_LIMIT)) if s is None else s for s in seeds]
        chosen = np.ones(self.num_envs, bool) if mask is None else mask
        seeded = chosen & np.array([s is not None for s in seeds])
        going_on = chosen & ~seeded  # their stream's next episode
        obs = None  # the envs left alone keep their observation
        if going_on.any():
            obs, self._vec = self._fns.restart(self._vec, jnp.asarray(going_on), self._values)
        elif not seeded.all():
            obs = self._fns.observe(self._vec.env)
        if seeded.any():  # new streams, from their seeds
            keys = jax.random.key_data(_seed_keys([s or 0 for s in seeds]))
            fresh_obs, fresh = self._fns.reset(keys, self._values)
            into = jnp.asarray(seeded)
            self._vec = fresh if obs is None else select(into, fresh, self._vec)
            obs = fresh_obs if obs is None else select(into, fresh_obs, obs)
        self._force = np.where(chosen, 0.0, self._force)
        self._ended = self._ended & ~chosen
        return np.array(obs, np.float32), {}

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """(obs [N, obs_size] float32, rewards [N] float32, terminations [N] bool,
        truncations [N] bool, infos), autoresetting as `autoreset_mode` says (the class)."""
        if self._vec is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        actions = as_action(self.action_space, actions)
        same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        if same_step:
            self._vec, out = self._fns.step(self._vec, actions, self._values)
        else:  # NEXT_STEP restarts the envs that ended last step; DISABLED none
            next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
            restart = self._ended if next_step else np.zeros(self.num_envs, bool)
            self._vec, out = self._fns.step_next(self._vec, actions, self._values, restart)
        out, n = np.asarray(out), self.env.obs_size
        term, trunc = out[:, 2 * n + 1] > 0, out[:, 2 * n + 2] > 0
        self._force = out[:, 2 * n + 3].copy()
        self._ended = term | trunc
        infos = _final_infos(self._ended, out[:, n : 2 * n]) if same_step else {}
        return out[:, :n].astype(np.float32), out[:, 2 * n].astype(np.float32), term, trunc, infos

    def render(self) -> tuple[np.ndarray, ...] | None:
        """N frames [400, 600, 3] uint8 of the current states (None without a render mode)."""
        if self.render_mode is None:
            logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self._vec is None:
            raise gymnasium.error.ResetNeeded("call reset() before render()")
        return tuple(_render(self.params, self.state, self._force))


register_gymnasium_envs()
