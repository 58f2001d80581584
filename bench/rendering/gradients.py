"""Gradients through the physics across horizons (studies/gradient_horizons.py), on
the double swing-up (studies/double_swingup.py) and in the toolbox's examples."""

from __future__ import annotations

from rendering.core import _env_steps, _growth, _never, _span, load, measured, renders, table
from rendering.double_pendulum import CHAOS
from rendering.seeds import SEEDS, _seeds_pair

HORIZONS = "studies/results/gradient_horizons.json"
HORIZON_COLUMNS = (32, 64, 128, 512)
EARLY = 8  # the horizons up to which the double pendulum's untrained gradient is still clean


def _curves() -> tuple[dict, dict]:
    """(gradient_horizons' report, {("single" or "double", "MLP" or "LQR"): {steps: figures}})."""
    report = load(HORIZONS)
    curves = {}
    for r in report["results"].values():
        system = "single" if r["system"].startswith("single") else "double"
        policy = "LQR" if r["policy"] == "LQR" else "MLP"
        curves[system, policy] = {int(h): v for h, v in r["horizons"].items()}
    return report, curves


def _norm(curve: dict, steps: int) -> str:
    return _growth(curve[steps]["grad_norm"]["median"])


@renders("gradient_horizons")
def gradient_horizons_table() -> str:
    """docs/gradients.md's table: |grad| at four horizons, the SNR from SHAC's window on and
    the exponent at the longest horizon, per system and policy."""
    report = load(HORIZONS)
    seeds, window = report["seeds"], report["windows_steps"]["SHAC"]
    rows = []
    for r in report["results"].values():
        h = {int(k): v for k, v in r["horizons"].items()}
        cells = []
        for n in HORIZON_COLUMNS:
            g = h[n]["grad_norm"]
            cells.append(f"{_growth(g['median'])} [{_growth(g['p10'])}, {_growth(g['p90'])}]")
            if g["non_finite"]:
                cells[-1] += f" ({g['non_finite']} of {seeds} seeds overflow)"
        snr = _span([v["snr"]["median"] for k, v in h.items() if k >= window], lambda v: f"{v:.2f}")
        last = h[max(h)]
        exponent = f"{last['lyapunov_per_s']:+.2g} 1/s (over {last['seconds']:g} s)"
        rows.append([f"{r['system'].split(' (')[0]}, {r['policy']}", *cells, snr, exponent])
    header = ["system, policy", *(f"H = {n}" for n in HORIZON_COLUMNS)]
    header += [f"SNR from {window} steps on", f"exponent at {max(h)} steps"]
    caption = (
        f"Median |grad| over {seeds} seeds [10th, 90th percentile across seeds]; "
        f"{measured(report)}."
    )
    return caption + "\n\n" + table(header, rows, "l" + "r" * (len(header) - 1))


@renders("gradient_lqr_end")
def gradient_lqr_end() -> str:
    """Under LQR: the gradient's norm at the longest horizon on each system, and how far its
    10th and 90th percentiles across seeds lie from it."""
    _, curves = _curves()
    ends = {s: curves[s, "LQR"][max(curves[s, "LQR"])]["grad_norm"] for s in ("single", "double")}
    spread = max(abs(g[q] / g["median"] - 1) for g in ends.values() for q in ("p10", "p90"))
    return (
        f"it ends at {_growth(ends['single']['median'])} on the single pole and "
        f"{_growth(ends['double']['median'])} on the double pendulum, with the 10th and 90th "
        f"percentiles across seeds within {100 * spread:.0f}% of it"
    )


@renders("gradient_lqr_exponent")
def gradient_lqr_exponent() -> str:
    """Under LQR: the exponent at the longest horizon on each system."""
    _, curves = _curves()
    last = {s: curves[s, "LQR"][max(curves[s, "LQR"])] for s in ("single", "double")}
    return (
        f"{last['single']['lyapunov_per_s']:+.2g} 1/s (single pole) and "
        f"{last['double']['lyapunov_per_s']:+.2g} 1/s (double pendulum)"
    )


@renders("gradient_single_growth")
def gradient_single_growth() -> str:
    """The single pole's untrained gradient: its growth from SHAC's window to the longest
    horizon."""
    report, curves = _curves()
    c, window = curves["single", "MLP"], report["windows_steps"]["SHAC"]
    last = max(c)
    fold = c[last]["grad_norm"]["median"] / c[window]["grad_norm"]["median"]
    return (
        f"about {float(f'{fold:.2g}'):,.0f}-fold from {window} to {last} steps "
        f"({c[window]['seconds']:g} s to {c[last]['seconds']:g} s)"
    )


@renders("gradient_single_snr")
def gradient_single_snr() -> str:
    """The single pole's untrained gradient: the smallest and largest SNR over all horizons."""
    _, curves = _curves()
    snr = [v["snr"]["median"] for v in curves["single", "MLP"].values()]
    return f"between {min(snr):.2g} and {max(snr):.2g}"


@renders("gradient_apg_window")
def gradient_apg_window() -> str:
    """The single pole's untrained gradient at the horizons either side of APG's window."""
    report, curves = _curves()
    c, window = curves["single", "MLP"], report["windows_steps"]["APG"]
    below, above = max(h for h in c if h <= window), min(h for h in c if h >= window)
    return (
        f"between H = {below} and H = {above}, where the norm is {_norm(c, below)} and "
        f"{_norm(c, above)}"
    )


@renders("gradient_double_norms")
def gradient_double_norms() -> str:
    """The double pendulum's untrained gradient from SHAC's window to the longest horizon."""
    report, curves = _curves()
    c, w = curves["double", "MLP"], report["windows_steps"]["SHAC"]
    last = max(c)
    lost = c[last]["grad_norm"]["non_finite"]
    end = (
        f"float64 overflows on {lost} of {report['seeds']} seeds"
        if lost
        else f"it reaches {_norm(c, last)}"
    )
    return (
        f"Its norm is {_norm(c, w)} at SHAC's window ({w} steps, {c[w]['seconds']:g} s) and "
        f"{_norm(c, 2 * w)} at {2 * w} steps. At {4 * w} steps it is {_norm(c, 4 * w)}, and "
        f"over {last} steps ({c[last]['seconds']:g} s) {end}."
    )


@renders("gradient_double_spread")
def gradient_double_spread() -> str:
    """The double pendulum's untrained gradient: its 90th over its 10th percentile across
    seeds, at the horizons from SHAC's window on where no seed overflows."""
    report, curves = _curves()
    c, w = curves["double", "MLP"], report["windows_steps"]["SHAC"]
    kept = [h for h in c if h >= w and not c[h]["grad_norm"]["non_finite"]]
    ratios = [c[h]["grad_norm"]["p90"] / c[h]["grad_norm"]["p10"] for h in kept]
    return (
        f"{_growth(min(ratios))}x to {_growth(max(ratios))}x the 10th at every horizon from "
        f"{min(kept)} to {max(kept)} steps"
    )


@renders("gradient_double_snr")
def gradient_double_snr() -> str:
    """The double pendulum's untrained gradient: its SNR up to EARLY steps, at SHAC's window
    and beyond."""
    report, curves = _curves()
    c, w = curves["double", "MLP"], report["windows_steps"]["SHAC"]
    snr = lambda hs: _span([c[h]["snr"]["median"] for h in hs], lambda v: f"{v:.2g}")
    return (
        f"is {snr([h for h in c if h <= EARLY])} up to {EARLY} steps, drops to {snr([w])} by "
        f"{w} steps, and stays at {snr([h for h in c if h >= w])}"
    )


@renders("gradient_double_exponent")
def gradient_double_exponent() -> str:
    """The double pendulum's exponent under the untrained policy at the longest horizon, and
    the time a difference takes to grow e-fold at that rate."""
    _, curves = _curves()
    c = curves["double", "MLP"]
    rate = c[max(c)]["lyapunov_per_s"]
    return (
        f"{rate:+.2g} 1/s, which is chaos: a difference in the start grows e-fold every "
        f"{1 / rate:.2g} s"
    )


@renders("gradient_double_early")
def gradient_double_early() -> str:
    """The double pendulum's untrained gradient up to EARLY steps: its SNR and largest norm."""
    _, curves = _curves()
    early = [v for h, v in curves["double", "MLP"].items() if h <= EARLY]
    snr = _span([v["snr"]["median"] for v in early], lambda v: f"{v:.2g}")
    norm = _growth(max(v["grad_norm"]["median"] for v in early))
    return f"up to {EARLY} steps, where the SNR is {snr} and the norm at most {norm}"


@renders("gradient_explodes")
def gradient_explodes() -> str:
    """The untrained gradient at four SHAC windows on the double pendulum and on the single
    pole."""
    report, curves = _curves()
    n = 4 * report["windows_steps"]["SHAC"]
    return (
        f"{_norm(curves['double', 'MLP'], n)} at {n} steps, where the single pole's is "
        f"{_norm(curves['single', 'MLP'], n)}"
    )


@renders("chaos_single")
def chaos_single() -> str:
    """The single pole's uncontrolled Jacobian: its largest median over the horizons measured."""
    r = load(CHAOS)["results"]["single pole, none"]["horizons"]
    largest = max(v["median"] for v in r.values())
    return f"stays below {_growth(largest)} over {max(v['seconds'] for v in r.values()):g} s"


# --- the toolbox (examples/, bench/seeds.py) ----------------------------------------------


@renders("toolbox_apg_swingup")
def toolbox_apg_swingup() -> str:
    """APG's swing-up seeds with its tuned defaults: the final return's IQM and the median
    env steps to solved."""
    pair = _seeds_pair(SEEDS, "APG, swingup")
    a, seeds = pair["aggregate"], [r["seed"] for r in pair["runs"]]
    steps = _never(a["env_steps_to_solved"]["median"], _env_steps)
    return (
        f"{a['final_return_iqm']:.0f} (IQM of seeds {seeds[0]}-{seeds[-1]}, after a median "
        f"{steps} env steps)"
    )


X64 = "bench/results/x64_cost.json"


@renders("x64_cost")
def x64_cost() -> str:
    """docs/gradients.md: float64 training's cost and outcome on the double swing-up."""
    report = load(X64)
    m = report["medians"]
    costs = ", ".join(
        f"{name.upper()} {m[f'{name} float64']['ratio']:.2f}x "
        f"({m[f'{name} float32']['train_s_per_m_steps']:.0f} s per million env steps in "
        f"float32, {m[f'{name} float64']['train_s_per_m_steps']:.0f} s in float64)"
        for name in ("apg", "shac")
    )
    ends = "; ".join(
        f"{o['agent'].upper()} seed {o['seed']} in {'float64' if o['x64'] else 'float32'} "
        f"ends after {_env_steps(o['env_steps'])} env steps at a return of "
        f"{o['return_mean']:.0f}, success {o['success']:.2f}"
        for o in report["outcomes"]
    )
    return (
        f"Training in float64 takes {costs}, medians of {report['rounds']} runs of "
        f"{report['steps']:,} env steps each; {ends} ({measured(report)})"
    )
