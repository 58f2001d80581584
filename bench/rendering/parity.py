"""Parity with MuJoCo (bench/mujoco_parity.py) and sim-to-sim (examples/sim2sim.py)."""

from __future__ import annotations

import re

from rendering.core import _env_steps, _error, _growth, load, measured, renders, table

PARITY = "bench/results/mujoco_parity.json"
PARITY_LABELS = {
    "inverted_pendulum_v5": "`inverted_pendulum_v5`",
    "without pole_tilt": "without `pole_tilt`",
    "a Hunt-Crossley wall instead": "a Hunt-Crossley wall instead (7.5e3 N/m, 2.8e4 N s/m^2)",
    "as modelled": "as modelled, float64",
    "without slider gravity": "without gravity's 1e-5 along the slider",
    "thin-rod inertia": "thin rods instead of capsules",
    "euler instead of rk4": "Euler instead of RK4",
    "without damping": "without joint damping",
}


def _parity_rows(variants: dict, steps: list[str], solver_note: bool = False) -> list[list[str]]:
    rows = []
    for name, v in variants.items():
        at_limit = _error(v["one_step"]["at the limit"]["max"])
        solver = v.get("one_step_at_the_limit_mujoco_solver_to_1e-15")
        if solver_note and solver is not None:
            at_limit += f" ({_error(solver)} against MuJoCo's solver run to 1e-15)"
        opened = v["open_loop_median_max_error"]
        rows.append(
            [
                PARITY_LABELS.get(name, name),
                _error(v["one_step"]["away from the limit"]["max"]),
                at_limit,
            ]
            + [_error(opened[k]) for k in steps]
        )
    return rows


@renders("parity_pendulum")
def parity_pendulum() -> str:
    """docs/sim2sim.md's table: inverted_pendulum_v5's step against MuJoCo's, and what each
    term of the model is worth."""
    report = load(PARITY)
    steps = ["1", "10", "20", "30"]
    header = [
        "model", "one step, |x| < 0.8", "one step, at the limit (x in [0.9, 1.02])",
        "open loop after 1 step", "10", "20", "30",
    ]  # fmt: skip
    rows = _parity_rows(report["results"], steps, solver_note=True)
    caption = f"Largest error of the state, float64; {measured(report)}."
    return caption + "\n\n" + table(header, rows, "lrrrrrr")


@renders("parity_inside")
def parity_inside() -> str:
    """How many of inverted_pendulum_v5's open loops are still inside after 30 steps."""
    counted = load(PARITY)["results"]["inverted_pendulum_v5"]["open_loop_trajectories_counted"]
    return f"{counted['30']} of {counted['1']}"


@renders("parity_headline")
def parity_headline() -> str:
    """The README's one-step agreement of inverted_pendulum_v5 with MuJoCo, away from the
    slider's ends and at them (against MuJoCo's solver run to 1e-15)."""
    found = load(PARITY)["results"]["inverted_pendulum_v5"]
    away = found["one_step"]["away from the limit"]["max"]
    ends = found["one_step_at_the_limit_mujoco_solver_to_1e-15"]
    return (
        f"to {_error(away)}; at the slider's ends to {_error(ends)} against MuJoCo's solver "
        "run to 1e-15"
    )


@renders("parity_double")
def parity_double() -> str:
    """docs/world.md's table: the double pendulum's step against MuJoCo's."""
    report = load(PARITY)
    steps = ["20", "60"]
    header = [
        "model",
        "one step, |x| < 0.8",
        "one step, at the limit",
        "open loop, 20 steps",
        "60 steps",
    ]
    rows = _parity_rows(report["inverted_double_pendulum_v5"], steps)
    caption = f"Largest error of a position or velocity; {measured(report)}."
    return caption + "\n\n" + table(header, rows, "lrrrr")


# --- sim-to-sim (examples/sim2sim.py, bench/mujoco_parity.py) ----------------------------

SIM2SIM = "docs/media/sim2sim/sim2sim.json"
SIM2SIM_CONSTANTS = {
    "cart_mass": "cart mass (kg)",
    "pole_mass": "pole mass (kg)",
    "pole_inertia": "pole inertia about its centre of mass (kg m^2)",
    "cart_damping": "cart damping (N s/m)",
    "pole_friction": "hinge damping (N m s)",
}
SIM2SIM_MODELS = {
    "identified": "identified constants",
    "nominal": "nominal (MuJoCo's)",
    "randomised": "nominal, randomised",
}


@renders("parity_solver")
def parity_solver() -> str:
    """MuJoCo's constraint solver against rlcart's closed form at the slider's limit: the
    median and the largest error of one step, and the largest with MuJoCo's tolerance at
    1e-15."""
    v = load(PARITY)["results"]["inverted_pendulum_v5"]
    limit = v["one_step"]["at the limit"]
    return (
        f"its answers are {_error(limit['median'])} off the exact ones at the median and "
        f"{_error(limit['max'])} at worst, and with its tolerance set to 1e-15 the two agree to "
        f"{_error(v['one_step_at_the_limit_mujoco_solver_to_1e-15'])}"
    )


@renders("sim2sim_record")
def sim2sim_record() -> str:
    """How many recorded MuJoCo episodes ended early, and how many were kept."""
    record = load(SIM2SIM)["record"]
    return (
        f"{record['dropped']} episodes ended early (|theta| > 0.2) and were dropped, leaving "
        f"{record['episodes']}"
    )


@renders("sim2sim_fit")
def sim2sim_fit() -> str:
    """The identification's seconds and its loss before and after."""
    fit = load(SIM2SIM)["identify"]
    return (
        f"It took {fit['seconds']:.0f} s, and the loss fell from {_growth(fit['loss'][0])} to "
        f"{_growth(fit['loss'][-1])}"
    )


@renders("sim2sim_identified")
def sim2sim_identified() -> str:
    """docs/sim2sim.md's table: each fitted constant against MuJoCo's."""
    report = load(SIM2SIM)
    fit = report["identify"]
    rows = [
        [
            label,
            f"{fit['fitted'][k]:.7g}",
            f"{fit['true'][k]:.7g}",
            f"{100 * fit['relative_error'][k]:+.3f}%",
        ]
        for k, label in SIM2SIM_CONSTANTS.items()
    ]
    header = ["constant", "identified", "MuJoCo", "error"]
    return f"{measured(report)}.\n\n" + table(header, rows, "lrrr")


@renders("sim2sim_combinations")
def sim2sim_combinations() -> str:
    """The largest error of the five identifiable combinations against MuJoCo's."""
    report = load(SIM2SIM)
    fitted, true = report["identify"]["combinations"], report["true"]
    worst = max(abs(fitted[k] / true[k] - 1) for k in true)
    return f"within {100 * worst:.2g}%"


@renders("sim2sim_prediction")
def sim2sim_prediction() -> str:
    """docs/sim2sim.md's table: the held-out prediction error of theta for three models."""
    report = load(SIM2SIM)
    labels = {
        "nominal": "nominal (MuJoCo's constants)",
        "identified": "identified",
        "wrong": "wrong (pole mass halved)",
    }
    rows = [[labels[k], _error(v)] for k, v in report["prediction_rms_theta"].items()]
    return f"{measured(report)}.\n\n" + table(["model", "RMS error (rad)"], rows, "lr")


@renders("sim2sim_transfer")
def sim2sim_transfer() -> str:
    """docs/sim2sim.md's table: each train.py run, its model and agent, and its policy in
    MuJoCo."""
    report = load(SIM2SIM)
    rows = []
    for name, r in report["runs"].items():
        model = re.fullmatch(r"(.*) \(\w+\)", name)[1]
        rows.append(
            [
                SIM2SIM_MODELS.get(model, model),
                r["agent"].upper(),
                f"{r['train_process_s']:.1f}",
                _env_steps(r["env_steps"]),
                f"{r['rlcart_success']:.2f}",
                f"{r['mujoco_success']:.2f}",
                f"{r['mujoco_return_mean']:.1f}",
            ]
        )
    header = [
        "trained on", "agent", "train.py process (s)", "env steps", "rlcart success",
        "MuJoCo success (1,000 steps)", "MuJoCo return",
    ]  # fmt: skip
    episodes = {r["episodes"] for r in report["runs"].values()}
    caption = f"MuJoCo over {'/'.join(map(str, episodes))} episodes each; {measured(report)}."
    return caption + "\n\n" + table(header, rows, "llrrrrr")


@renders("sim2sim_time")
def sim2sim_time() -> str:
    """The whole train.py process on the identified constants, its time to solved, and
    MuJoCo's own env over the same steps, in the same run."""
    report = load(SIM2SIM)
    run, mujoco = report["runs"]["identified (APG)"], report["mujoco_1M_steps_s"]
    return (
        f"Training APG on the identified constants took {run['train_process_s']:.1f} s for the "
        f"whole process: imports, a cold compile, and training to solved at "
        f"{run['solved']['process_s']:.1f} s. In the same run, "
        f"{_env_steps(mujoco['measured_steps'])} steps of MuJoCo's own env through "
        f"Gymnasium's vector API (`make_vec`, sync, {mujoco['num_envs']} envs, random actions) "
        f"took {mujoco['seconds']:.1f} s"
    )


@renders("sim2sim_mispredict")
def sim2sim_mispredict() -> str:
    """The wrong and the identified models' held-out RMS error of theta."""
    rms = load(SIM2SIM)["prediction_rms_theta"]
    return (
        f"the wrong model mispredicts the pole's angle by {_error(rms['wrong'])} rad RMS over "
        f"one second, and the identified one by {_error(rms['identified'])}"
    )
