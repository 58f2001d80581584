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
    assert out["mpc_alive"] == 1.0
    # Swing-up MPC (measured -712, 16 of 16 up): better than doing nothing (about -1950).
    assert out["swingup_return"] > -1800 and out["swingup_up"] > 0.5


def test_sysid_example():
    out = _run("sysid")
    good, wrong = out["rk4 model"], out["semi-implicit model"]
    assert max(good[f] for f in ("cart_mass", "pole_mass", "pole_half_length")) < 0.02
    assert max(good["cart_friction"], good["pole_friction"]) < 0.10
    assert wrong["pole_friction"] > 0.15  # the integrator mismatch lands in the friction
    assert max(wrong[f] for f in ("cart_mass", "pole_mass", "pole_half_length")) < 0.02


def test_robustness_example(tmp_path):
    out = _run("robustness", "--out", str(tmp_path / "grid.png"))
    nominal, randomised = out["nominal"], out["randomised"]
    # Trained over the grid's range, the policy holds across all of it. How far the
    # nominal policy generalises depends on its seed (the small run's worst cell,
    # measured: 1.0, 0.98 and 0.59 for seeds 0, 1, 2), so it is only bounded above.
    assert randomised["min_success"] > 0.95
    assert randomised["min_success"] >= nominal["min_success"]
    assert randomised["mean_success"] >= nominal["mean_success"]
    assert (tmp_path / "grid_randomised.png").is_file() and (
        tmp_path / "grid_nominal.png"
    ).is_file()


def test_diagnostics_example():
    out = _run("diagnostics")
    weak, actor, lqr = out["too-weak linear"], out["random-init APG actor"], out["LQR"]
    # Growth follows the closed-loop unstable rate (measured 1.96 against 1.89 1/s) ...
    assert abs(weak["measured_rate"] - weak["predicted_rate"]) < 0.1 * weak["predicted_rate"]
    assert actor["measured_rate"] > 0.7 * actor["predicted_rate"] > 0  # 1.75 against 2.20
    assert actor["grad_norm"]["128"] > 3 * actor["grad_norm"]["32"]  # measured 5x
    # ... and stays bounded under LQR.
    assert max(lqr["jacobian_norm"].values()) < 20 and lqr["predicted_rate"] < 0
    assert lqr["grad_norm"]["128"] < 10 * max(lqr["grad_norm"]["32"], 0.1)
