"""Every example under examples/ runs at reduced size (--small) and shows what it claims."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import seeding

ROOT = Path(__file__).resolve().parents[1]


def _run(name: str, *args: str, seeded: bool = True) -> dict:
    """examples/<name>.py --small args... (and --seed, shifted, where it draws at random):
    the JSON line it prints last."""
    seed = [f"--seed={seeding.seed(0)}"] if seeded else []
    result = subprocess.run(
        [sys.executable, str(ROOT / "examples" / f"{name}.py"), "--small", *args, *seed],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_sensitivity_example():
    out = _run("sensitivity", seeded=False)  # nothing random in it
    assert out["force_jacobian"] == pytest.approx(
        [0.00019021, 0.01902054, -7.0970666e-05, -0.00709707], rel=3e-5
    )
    assert out["early_vs_late"] > 5  # early pushes are amplified by the upright pole


def test_control_example():
    out = _run("control", "--swingup")
    assert out["open_loop_drop"] > 0.8  # measured 82.2%, this cost's optimum with 18 N
    # No force sequence at all does better than the linearised least-squares bound (86.5%).
    assert out["open_loop_drop"] < out["unconstrained_linear_bound"] < 0.9
    assert out["mpc_alive"] == 1.0  # MPC kept every start up on each of ten seeds
    # Swing-up MPC from 4 starts, over ten seeds: mean returns -646 to -1184, every start up
    # for the last 40 steps; doing nothing scores about -1950.
    assert out["swingup_return"] > -1800 and out["swingup_up"] > 0.5


def test_sysid_example():
    """Through noisy data the right model (RK4, as the data were made) recovers the masses
    and length within 2% and the frictions within 15%. The integrator claim is checked on
    noise-free data, where it holds by construction: the right model fits exactly (errors
    about 1e-6) and the semi-implicit one cannot, its mismatch landing in the pole's
    friction (32-43% off over the force draws tried) while its masses stay within 3%."""
    good = _run("sysid")["rk4 model"]
    masses = ("cart_mass", "pole_mass", "pole_half_length")
    assert max(good[f] for f in masses) < 0.02
    assert max(good["cart_friction"], good["pole_friction"]) < 0.15
    exact = _run("sysid", "--noise", "0")
    good, wrong = exact["rk4 model"], exact["semi-implicit model"]
    assert max(good.values()) < 1e-3
    assert wrong["pole_friction"] > max(0.1, 100 * good["pole_friction"])
    assert max(wrong[f] for f in masses) < 0.03


def test_robustness_example(tmp_path):
    out = _run("robustness", "--out", str(tmp_path / "grid.png"))
    nominal, randomised = out["nominal"], out["randomised"]
    # Both policies balance over most of the 5 x 5 grid of pole masses and lengths (an
    # untrained one scores about 0). The reduced runs (1,024 envs, 120 updates) train the
    # randomised policy past the point where it has learned on every seed tried: with half
    # as many updates one seed's stalled at a grid mean of 0.23. Which policy is the more
    # robust depends on the seed, so no ordering is asserted.
    for policy in (nominal, randomised):
        assert policy["mean_success"] > 0.5 and policy["min_success"] <= policy["mean_success"]
    assert randomised["min_success"] > 0.2
    assert (tmp_path / "grid_randomised.png").is_file() and (
        tmp_path / "grid_nominal.png"
    ).is_file()


def test_diagnostics_example():
    out = _run("diagnostics")
    weak, actor, lqr = out["too-weak linear"], out["random-init APG actor"], out["LQR"]
    # Figures measured over ten seeds (the starts and the actor's initial weights).
    # The Jacobian grows at the closed-loop unstable rate: 1.954-1.965 against 1.887 1/s.
    assert abs(weak["measured_rate"] - weak["predicted_rate"]) < 0.1 * weak["predicted_rate"]
    # A random-init actor's closed loop is unstable (1.87-12.7 1/s, which depends on the
    # seed; where it is high the pole has left the linear range before H = 32, so its
    # growth there is not compared with the rate), and its gradient grows with the horizon:
    # 2.9-235 times from H = 32 to 128.
    assert actor["predicted_rate"] > 0
    assert actor["grad_norm"]["128"] > 1.5 * actor["grad_norm"]["32"]
    # Under LQR the Jacobian stays bounded (at most 10.13) and so does the gradient (5.2-5.4
    # times from H = 32 to 128, where the actor's grew up to 235 times).
    assert max(lqr["jacobian_norm"].values()) < 20 and lqr["predicted_rate"] < 0
    assert lqr["grad_norm"]["128"] < 10 * max(lqr["grad_norm"]["32"], 0.1)
