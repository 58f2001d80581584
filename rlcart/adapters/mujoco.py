"""MuJoCo's cart-pole, Gymnasium's `InvertedPendulum-v5`, beside rlcart's model of it (the
`inverted_pendulum_v5` task): read its constants from the compiled model, step both from the
same states, record trajectories for system identification, and run an rlcart policy in it.

Needs the `mujoco` extra (`pip install "rlcart[mujoco]"`: Gymnasium's MuJoCo envs).
Conventions: rlcart's states are [x, x_dot, theta, theta_dot], MuJoCo's observations
[x, theta, x_dot, theta_dot]; rlcart's action a in [-1, 1] is MuJoCo's action 3a (its
space is [-3, 3], gear 100 N), so `force_max` is 300 N.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from rlcart.systems.cartpole import MUJOCO_CTRL_MAX, MUJOCO_GEAR

__all__ = [
    "DOUBLE_ENV_ID",
    "DOUBLE_TASK",
    "ENV_ID",
    "MUJOCO_CTRL_MAX",
    "MUJOCO_GEAR",
    "TARGETS",
    "TASK",
]  # and the functions
ENV_ID = "InvertedPendulum-v5"
DOUBLE_ENV_ID = "InvertedDoublePendulum-v5"  # rlcart.systems.double_pendulum models it
TASK = "inverted_pendulum_v5"  # the rlcart task that models it
DOUBLE_TASK = "inverted_double_pendulum_v5"
# What evaluate.py's transfer= accepts: MuJoCo's env id -> the rlcart task that models it
# (its policies see the same observations and act in [-1, 1], MuJoCo's ctrlrange scaled).
TARGETS = {ENV_ID: TASK, DOUBLE_ENV_ID: DOUBLE_TASK}


def _gymnasium():
    try:
        import gymnasium as gym
        import mujoco  # noqa: F401
    except ImportError as err:
        raise ImportError(
            f"{ENV_ID} needs MuJoCo: pip install 'rlcart[mujoco]' (make test installs it)"
        ) from err
    return gym


def make_env(env_id: str = ENV_ID, **kwargs):
    """gymnasium.make(env_id, **kwargs): InvertedPendulum-v5, or DOUBLE_ENV_ID."""
    return _gymnasium().make(env_id, **kwargs)


def ctrl_max(env) -> float:
    """MuJoCo's largest action (3.0 for InvertedPendulum-v5, 1.0 for the double
    pendulum): rlcart's action 1."""
    return float(env.unwrapped.model.actuator_ctrlrange[0, 1])


def _inertia_about(model, body: int, axis: np.ndarray) -> float:
    """A body's inertia about `axis` (world frame = body frame at q = 0) through its centre
    of mass: body_inertia in the body_iquat frame, projected."""
    import mujoco

    rotation = np.zeros(9)
    mujoco.mju_quat2Mat(rotation, model.body_iquat[body])
    rotation = rotation.reshape(3, 3)
    return float(axis @ (rotation @ np.diag(model.body_inertia[body]) @ rotation.T) @ axis)


def _slider_limit(model, slider: int) -> dict[str, float]:
    """The slider joint's range (x_limit) and soft limit (rlcart.systems.slider_limit's
    fields: margin, solref, solimp, the dof's invweight0) in a compiled model."""
    solref, solimp = model.jnt_solref[slider], model.jnt_solimp[slider]
    return {
        "x_limit": float(model.jnt_range[slider][1]),
        "limit_margin": float(model.jnt_margin[slider]),
        "limit_timeconst": float(solref[0]),
        "limit_dampratio": float(solref[1]),
        "limit_d0": float(solimp[0]),
        "limit_dwidth": float(solimp[1]),
        "limit_width": float(solimp[2]),
        "limit_midpoint": float(solimp[3]),
        "limit_power": float(solimp[4]),
        "limit_invweight": float(model.dof_invweight0[model.jnt_dofadr[slider]]),
    }


def model_params(env=None) -> dict[str, float]:
    """rlcart CartPoleParams values of the compiled MuJoCo model: the masses (body_mass), the
    distance from the hinge to the pole's centre of mass and its tilt off the pole's axis
    (body_ipos), the pole's inertia about the hinge's axis through its centre of mass
    (body_inertia in the body_iquat frame), the joints' damping, gravity, gear x ctrl range
    (force_max), timestep x frame_skip (dt), and the slider's range (x_limit) and soft
    limit (limit_*: margin, solref, solimp, invweight0)."""
    import mujoco

    env = env or make_env()
    model, frame_skip = env.unwrapped.model, env.unwrapped.frame_skip
    cart = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "cart")
    pole = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pole")
    slider = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "slider")
    hinge = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "hinge")
    com = model.body_ipos[pole]
    return {
        "gravity": float(-model.opt.gravity[2]),
        "cart_mass": float(model.body_mass[cart]),
        "pole_mass": float(model.body_mass[pole]),
        "pole_half_length": float(math.hypot(com[0], com[2])),
        "pole_inertia": _inertia_about(model, pole, model.jnt_axis[hinge]),
        "pole_tilt": float(math.atan2(com[0], com[2])),
        "cart_damping": float(model.dof_damping[model.jnt_dofadr[slider]]),
        "pole_friction": float(model.dof_damping[model.jnt_dofadr[hinge]]),
        "force_max": float(model.actuator_gear[0, 0] * model.actuator_ctrlrange[0, 1]),
        "dt": float(model.opt.timestep * frame_skip),
        **_slider_limit(model, slider),
    }


def double_pendulum_params(env=None):
    """rlcart.systems.double_pendulum.DoublePendulumParams of the compiled MuJoCo model of
    InvertedDoublePendulum-v5 (`env`, default a new one): masses, inertias about the hinges'
    axis, centres of mass, the hinge and tip offsets, damping, gravity, timestep x
    frame_skip and the slider limit's range, margin, solref, solimp and invweight0. Raises
    ValueError where the model has something the rlcart model lacks."""
    import mujoco

    from rlcart.systems.double_pendulum import DoublePendulumParams

    env = env or make_env(DOUBLE_ENV_ID)
    model, frame_skip = env.unwrapped.model, env.unwrapped.frame_skip

    def index(kind, name):
        return mujoco.mj_name2id(model, kind, name)

    body = {n: index(mujoco.mjtObj.mjOBJ_BODY, n) for n in ("cart", "pole", "pole2")}
    joint = {n: index(mujoco.mjtObj.mjOBJ_JOINT, n) for n in ("slider", "hinge", "hinge2")}
    axis = model.jnt_axis[joint["hinge"]]
    tip = model.site_pos[index(mujoco.mjtObj.mjOBJ_SITE, "tip")]
    checks = {
        "integrator": model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4,
        "planar": model.opt.gravity[1] == 0 and np.allclose(axis, [0, 1, 0]),
        "hinge2 axis": np.allclose(model.jnt_axis[joint["hinge2"]], axis),
        "centres on the poles' axes": all(
            model.body_ipos[body[n]][0] == 0 for n in ("pole", "pole2")
        ),
        "no armature or friction loss": not (
            model.dof_armature.any() or model.dof_frictionloss.any()
        ),
        "a symmetric slider limit": bool(model.jnt_limited[joint["slider"]])
        and model.jnt_range[joint["slider"]][0] == -model.jnt_range[joint["slider"]][1],
        "no hinge limits": not (
            model.jnt_limited[joint["hinge"]] or model.jnt_limited[joint["hinge2"]]
        ),
    }
    missing = [name for name, ok in checks.items() if not ok]
    if missing:
        raise ValueError(f"{DOUBLE_ENV_ID}'s model differs from rlcart's in: {', '.join(missing)}")
    damping = [float(model.dof_damping[model.jnt_dofadr[joint[n]]]) for n in joint]
    return DoublePendulumParams(
        cart_mass=float(model.body_mass[body["cart"]]),
        pole1_mass=float(model.body_mass[body["pole"]]),
        pole2_mass=float(model.body_mass[body["pole2"]]),
        pole1_inertia=_inertia_about(model, body["pole"], axis),
        pole2_inertia=_inertia_about(model, body["pole2"], axis),
        pole1_com=float(model.body_ipos[body["pole"]][2]),
        pole2_com=float(model.body_ipos[body["pole2"]][2]),
        pole1_length=float(model.body_pos[body["pole2"]][2]),
        tip_length=float(tip[2]),
        cart_damping=damping[0],
        hinge1_damping=damping[1],
        hinge2_damping=damping[2],
        gravity=float(-model.opt.gravity[2]),
        gravity_x=float(model.opt.gravity[0]),
        dt=float(model.opt.timestep * frame_skip),
        **_slider_limit(model, joint["slider"]),
        substeps=int(frame_skip),
    )


def to_rlcart(obs: np.ndarray) -> np.ndarray:
    """MuJoCo observations [..., x, theta, x_dot, theta_dot] -> rlcart states [..., x,
    x_dot, theta, theta_dot]."""
    obs = np.asarray(obs)
    return obs[..., [0, 2, 1, 3]]


def step_from(env, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """MuJoCo's next states (rlcart order, [N, 4]) from rlcart states [N, 4] under rlcart
    actions [N] in [-1, 1] (MuJoCo's action is 3a, as float32: its action space's dtype)."""
    base, scale = env.unwrapped, ctrl_max(env)
    out = []
    for state, action in zip(np.asarray(states), np.asarray(actions), strict=True):
        base.set_state(state[[0, 2]], state[[1, 3]])
        obs, *_ = base.step(np.array([scale * action], np.float32))
        out.append(to_rlcart(obs))
    return np.stack(out)


def double_step_from(env, q: np.ndarray, v: np.ndarray, actions: np.ndarray):
    """MuJoCo's InvertedDoublePendulum-v5 one env step (frame_skip steps) from each (q, v)
    [N, 3] (qpos, qvel) under actions [N]: (q, v [N, 3], the slider's constraint force [N],
    whether its limit acted [N])."""
    base, out = env.unwrapped, []
    for qk, vk, action in zip(np.asarray(q), np.asarray(v), np.asarray(actions), strict=True):
        base.set_state(np.asarray(qk, np.float64), np.asarray(vk, np.float64))
        base.do_simulation(np.array([action]), base.frame_skip)
        data = base.data
        out.append((data.qpos.copy(), data.qvel.copy(), data.qfrc_constraint[0], data.nefc > 0))
    q_next, v_next, limit, limited = zip(*out, strict=True)
    return np.stack(q_next), np.stack(v_next), np.asarray(limit), np.asarray(limited)


def model_step(params=None):
    """rlcart's counterpart of `step_from`: jitted (states [N, 4], actions [N] in [-1, 1]) ->
    next states [N, 4], rlcart's order, one step of the `inverted_pendulum_v5` task (its
    transition, no reset) with `params` (default: the task's)."""
    import jax
    import jax.numpy as jnp

    from rlcart.systems.cartpole import CartPoleEnvState
    from rlcart.tasks import make

    env, params = make(TASK, params)

    def step(state, action):
        s = CartPoleEnvState(*state, jnp.asarray(0, jnp.int32))
        n = env.transition(s, action, params)[0]
        return jnp.stack([n.x, n.x_dot, n.theta, n.theta_dot])

    return jax.jit(jax.vmap(step))


def record(
    controller: Callable[[np.ndarray, int], np.ndarray],
    episodes: int,
    steps: int,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, int]:
    """(states [B, steps + 1, 4] in rlcart's order, forces [B, steps] in newtons, episodes
    dropped): MuJoCo trajectories from its own reset distribution (seeds seed, seed + 1,
    ...), driven by `controller(obs [episodes, 4] (MuJoCo's order), t)` -> actions [episodes]
    in MuJoCo's units (clipped to [-3, 3], as MuJoCo does). An episode that MuJoCo ends
    (|theta| > 0.2) before `steps` is dropped, so every trajectory kept has the same length."""
    if not 1 <= steps <= 1000:
        raise ValueError(f"steps={steps} is invalid; expected 1 to 1,000 (MuJoCo's episode)")
    gym = _gymnasium()
    envs = gym.make_vec(ENV_ID, num_envs=episodes, vectorization_mode="sync")
    model = envs.envs[0].unwrapped.model
    gear, top = float(model.actuator_gear[0, 0]), ctrl_max(envs.envs[0])
    obs, _ = envs.reset(seed=seed)
    states, forces = [to_rlcart(obs)], []
    kept = np.ones(episodes, bool)
    for t in range(steps):
        ctrl = np.clip(np.asarray(controller(obs, t), np.float32).reshape(episodes), -top, top)
        obs, _, term, trunc, _ = envs.step(ctrl[:, None])
        kept &= ~term  # after a termination, the env's steps belong to its next episode
        forces.append(gear * ctrl.astype(np.float64))
        states.append(to_rlcart(obs))
    envs.close()
    states, forces = np.stack(states, 1)[kept], np.stack(forces, 1)[kept]
    return states, forces, int((~kept).sum())


def run_policy(
    act: Callable[[np.ndarray], np.ndarray],
    episodes: int = 100,
    seed: int = 0,
    env_id: str = ENV_ID,
):
    """Run `act(obs [episodes, obs_size] float32, MuJoCo's observation) -> rlcart actions
    [episodes, 1] in [-1, 1]` in MuJoCo's `env_id` (a key of TARGETS) through Gymnasium's
    vector API, one episode per env (seeds seed, seed + 1, ...); {success (fraction lasting
    the time limit, 1,000 steps), return_mean, return_std, length_mean, lengths, returns,
    max_abs_x (each episode's largest |cart position|, m: whether it reached the slider's
    limit, |x| = 1 with MuJoCo's soft constraint from 0.99 on the double pendulum) and
    max_abs_x_max}, MuJoCo's own rewards."""
    gym = _gymnasium()
    envs = gym.make_vec(env_id, num_envs=episodes, vectorization_mode="sync")
    scale = ctrl_max(envs.envs[0])
    obs, _ = envs.reset(seed=seed)
    alive = np.ones(episodes, bool)
    success = np.zeros(episodes, bool)
    returns, lengths = np.zeros(episodes), np.zeros(episodes, int)
    reach = np.abs(obs[:, 0]).astype(np.float64)  # observation 0 is the cart's position
    while alive.any():
        action = np.asarray(act(obs.astype(np.float32)), np.float32).reshape(episodes, 1)
        obs, reward, term, trunc, _ = envs.step(scale * np.clip(action, -1.0, 1.0))
        reach = np.where(alive, np.maximum(reach, np.abs(obs[:, 0])), reach)
        returns += np.where(alive, reward, 0.0)
        lengths += alive
        success |= alive & trunc & ~term
        alive &= ~(term | trunc)
    envs.close()
    return {
        "success": float(success.mean()),
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "length_mean": float(lengths.mean()),
        "lengths": lengths.tolist(),
        "returns": returns.tolist(),
        "max_abs_x": reach.tolist(),
        "max_abs_x_max": float(reach.max()),
    }
