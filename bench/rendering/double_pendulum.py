"""The double pendulum: SHAC, APG and PPO on inverted_double_pendulum_v5 seed by seed
(bench/seeds.py, studies/transfer_episodes.py), chaos (studies/chaos.py) and the double
swing-up (studies/double_swingup.py)."""

from __future__ import annotations

from rendering.core import (
    _env_steps,
    _growth,
    _never,
    _seconds,
    _span,
    command,
    load,
    measured,
    renders,
    sources_caption,
    table,
)
from rendering.seeds import SEEDS, SEEDS_HELDOUT, _seeds_pair
from rendering.training import AGENTS

IDP = "inverted_double_pendulum_v5"
IDP_SETS = {  # the seeds reports of SHAC on IDP
    "tuned": SEEDS,
    "heldout": SEEDS_HELDOUT,
}
TRANSFER_EPISODES = "studies/results/transfer_episodes.json"


def _transfers(agent: str, seeds: list[int]) -> tuple[dict, list[dict]]:
    """(studies/transfer_episodes.py's report, its row for each of `agent`'s IDP runs of
    `seeds`, in that order: MuJoCo's return, success and largest |x| over its episodes)."""
    report = load(TRANSFER_EPISODES)
    rows = {(r["agent"], r["seed"]): r for r in report["runs"].values() if "agent" in r}
    missing = [s for s in seeds if (agent, s) not in rows]
    if missing:
        raise ValueError(f"{TRANSFER_EPISODES} has no {agent} run of seeds {missing}")
    return report, [rows[agent, s] for s in seeds]


def _idp_shac(which: str) -> tuple[dict, dict, list[dict]]:
    """(SHAC's IDP pair of a seeds report, the transfer report, each seed's row of it)."""
    pair = _seeds_pair(IDP_SETS[which], f"SHAC, {IDP}")
    report, moved = _transfers("shac", [r["seed"] for r in pair["runs"]])
    return pair, report, moved


def _solved(pair: dict, seconds: bool = False) -> str:
    """'10 of 10 seeds, at 0.33-0.70 M env steps (median 0.49 M)': a seeds pair's solves,
    with the median seconds too if `seconds`; no median where most seeds never solve."""
    runs, a = pair["runs"], pair["aggregate"]
    steps = [r["solved_env_steps"] for r in runs if r["solved"]]
    text = f"{len(steps)} of {len(runs)} seeds"
    if steps:
        text += f", at {_span(steps, _env_steps)} env steps"
    if a["env_steps_to_solved"]["median"] is not None:
        median = _env_steps(a["env_steps_to_solved"]["median"])
        if seconds:
            median += f" and {_seconds(a['seconds_to_solved']['median'])}"
        text += f" (median {median})"
    return text


def _idp_table(which: str) -> str:
    """SHAC's seeds on IDP: solved and stopped in rlcart, then the policy in MuJoCo."""
    pair, report, moved = _idp_shac(which)
    runs = pair["runs"]
    k = lambda v: _never(v, lambda s: f"{s / 1e3:.0f}")
    rows = [
        ["solved at (k env steps)", *(k(r["solved_env_steps"]) for r in runs)],
        ["seconds to solved", *(_never(r["solved_s"], lambda s: f"{s:.1f}") for r in runs)],
        ["stopped at (k env steps)", *(k(r["env_steps"]) for r in runs)],
        ["success at the stop (2,048 episodes)", *(f"{r['final_success']:.4f}" for r in runs)],
        [f"MuJoCo return, {report['episodes']} episodes"]
        + [f"{t['mujoco return_mean']:,.0f}" for t in moved],
        ["MuJoCo episodes lasting 1,000 steps", *(f"{t['mujoco success']:.0%}" for t in moved)],
        ["largest |x| in MuJoCo", *(f"{t['mujoco max_abs_x']:.2f} m" for t in moved)],
    ]
    header = ["seed", *(str(r["seed"]) for r in runs)]
    caption = (
        f"{sources_caption([pair, report])} Training: {command(pair)}; in MuJoCo: "
        f"{command(report)}."
    )
    return caption + "\n\n" + table(header, rows, "l" + "r" * len(runs))


def _idp_both() -> tuple[list[tuple], list[dict], list[dict]]:
    """(both sets' `_idp_shac`, every seed's run, every seed's MuJoCo row), tuned then
    held out."""
    sets = [_idp_shac(w) for w in IDP_SETS]
    runs = [r for pair, _, _ in sets for r in pair["runs"]]
    moved = [t for _, _, ts in sets for t in ts]
    return sets, runs, moved


@renders("idp_shac_seeds")
def idp_shac_seeds() -> str:
    return _idp_table("tuned")


@renders("idp_shac_heldout")
def idp_shac_heldout() -> str:
    return _idp_table("heldout")


@renders("idp_shac_summary")
def idp_shac_summary() -> str:
    """Both sets of SHAC's IDP seeds: solved by, the medians, and the policies in MuJoCo."""
    sets, runs, moved = _idp_both()
    solved = [r["solved_env_steps"] for r in runs if r["solved"]]
    medians = [
        _never(p["aggregate"]["env_steps_to_solved"]["median"], _env_steps) for p, _, _ in sets
    ]
    returns = [t["mujoco return_mean"] for t in moved]
    episodes = sets[0][1]["episodes"]
    early = sum(round((1 - t["mujoco success"]) * episodes) for t in moved)
    who = "Every seed is" if len(solved) == len(runs) else f"{len(solved)} of {len(runs)} seeds are"
    return (
        f"{who} solved within {_env_steps(max(solved))} env steps (median {medians[0]} on the "
        f"tuned seeds, {medians[1]} held out), and {sum(v >= 9100 for v in returns)} of the "
        f"{len(moved)} policies score at least 9,100 in MuJoCo (the lowest {min(returns):,.0f}; "
        f"{early} of the {episodes * len(moved):,} episodes ended early)"
    )


@renders("idp_budgets")
def idp_budgets() -> str:
    """SHAC's env steps to the bar and to its stop over both sets, and PPO's to the bar."""
    sets, runs, moved = _idp_both()
    solved = [r["solved_env_steps"] for r in runs if r["solved"]]
    stops = [r["env_steps"] for r in runs]
    ppo = _seeds_pair(SEEDS, f"PPO, {IDP}")
    ppo_steps = [r["solved_env_steps"] for r in ppo["runs"] if r["solved"]]
    return (
        f"SHAC's tuned defaults get to the bar in rlcart in {_span(solved, _env_steps)} env "
        f"steps on {len(solved)} of {len(runs)} seeds, and stop within "
        f"{_span(stops, _env_steps)}, where {sum(t['mujoco return_mean'] >= 9100 for t in moved)} "
        f"of the {len(moved)} policies score at least 9,100 in MuJoCo's own env. rlcart's PPO "
        f"solves in {_span(ppo_steps, _env_steps)}"
    )


@renders("idp_apg")
def idp_apg() -> str:
    """APG's seeds solved on IDP with its tuned defaults."""
    return _solved(_seeds_pair(SEEDS, f"APG, {IDP}"))


@renders("idp_shac_solved")
def idp_shac_solved() -> str:
    """SHAC's seeds solved on IDP with its tuned defaults."""
    return _solved(_seeds_pair(SEEDS, f"SHAC, {IDP}"))


@renders("idp_ppo")
def idp_ppo() -> str:
    """PPO's seeds solved on IDP with its tuned defaults, and its median seconds."""
    return _solved(_seeds_pair(SEEDS, f"PPO, {IDP}"), seconds=True)


@renders("idp_agents")
def idp_agents() -> str:
    """The three agents on IDP, ordered by median env steps and by median seconds to solved."""
    pairs = {a: _seeds_pair(SEEDS, f"{label}, {IDP}") for a, label in AGENTS.items()}
    med = lambda a, key: pairs[a]["aggregate"][key]["median"] or float("inf")
    order = lambda key, fmt: ", ".join(
        f"{AGENTS[a]} {_never(pairs[a]['aggregate'][key]['median'], fmt)}"
        for a in sorted(pairs, key=lambda a: med(a, key))
    )
    return (
        f"Medians of env steps to solved: {order('env_steps_to_solved', _env_steps)}; of "
        f"seconds: {order('seconds_to_solved', _seconds)}. {sources_caption(list(pairs.values()))}"
    )


def _and(items: list[str]) -> str:
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} and {items[-1]}"


def _ranges(seeds: list[int]) -> str:
    """'0-9 and 1000-1009': sorted seeds as runs of consecutive ones."""
    runs = []
    for s in sorted(seeds):
        if runs and s == runs[-1][1] + 1:
            runs[-1][1] = s
        else:
            runs.append([s, s])
    return _and([f"{a}-{b}" if b > a else f"{a}" for a, b in runs])


@renders("transfer_episodes")
def transfer_episodes() -> str:
    """MuJoCo's transfer episodes run from their starts in rlcart: for how many policies the
    episodes that ended early are the same, and the failure rates over MuJoCo's episodes
    and over rlcart's own starts."""
    report = load(TRANSFER_EPISODES)
    runs = [r for r in report["runs"].values() if "agent" in r]
    same = sum(r["mujoco"] == r["rlcart float32"] == r["rlcart float64"] for r in runs)
    who = {}
    for r in runs:
        who.setdefault(AGENTS[r["agent"]], []).append(r["seed"])
    named = _and([f"{agent}'s seeds {_ranges(s)}" for agent, s in who.items()])
    lost = [r for r in runs if r["mujoco"]]
    mujoco = 100 * sum(len(r["mujoco"]) for r in runs) / (report["episodes"] * len(runs))
    own = 100 * sum(r["rlcart failure rate"] for r in runs) / len(runs)
    return (
        f"{len(runs)} tuned policies ({named}), rlcart ended early exactly the episodes "
        f"MuJoCo did for {same}, in float32 and in float64. {len(lost)} of them lost any of "
        f"MuJoCo's {report['episodes']} episodes; on average the policies lost {mujoco:.2f}% "
        f"of those and {own:.2f}% of {report['rate_starts']:,} of rlcart's own starts "
        f"(`--rate {report['rate_starts']}`, the same reset distribution) "
        f"({measured(report)})"
    )


CHAOS = "studies/results/chaos.json"
CHAOS_HORIZONS = ("1", "10", "50", "100", "200", "400")


@renders("chaos_table")
def chaos_table() -> str:
    """How the state Jacobian grows with the horizon, with no control and under LQR."""
    report = load(CHAOS)
    rows = []
    for name, r in report["results"].items():
        system, controller = name.split(", ")
        last = r["horizons"][CHAOS_HORIZONS[-1]]
        exponent = f"{last['lyapunov_per_s']:+.2f} 1/s (over {last['seconds']:g} s)"
        label = f"{system} ({1000 * r['dt']:.0f} ms), {controller.replace('lqr', 'LQR')}"
        rows.append([label, *(_growth(r["horizons"][h]["median"]) for h in CHAOS_HORIZONS)])
        rows[-1].append(exponent)
    header = ["system, controller", "1 step", *CHAOS_HORIZONS[1:]]
    header.append(f"finite-time Lyapunov exponent at {CHAOS_HORIZONS[-1]} steps")
    caption = f"{measured(report)}."
    return caption + "\n\n" + table(header, rows, "l" + "r" * (len(header) - 1))


@renders("chaos_growth")
def chaos_growth() -> str:
    """The double pendulum's uncontrolled Jacobian at the longest horizon."""
    last = load(CHAOS)["results"]["double pendulum, none"]["horizons"][CHAOS_HORIZONS[-1]]
    return f"to {_growth(last['median'])} in {last['seconds']:g} s"


# --- the double swing-up (studies/double_swingup.py) -------------------------------------

SWINGUP2 = "studies/results/double_swingup.json"
SWINGUP2_POLICIES = (  # its policies, in its order: (agent, the method, a short name)
    ("ppo", "PPO, tuned defaults (the run stops when solved)", "PPO tuned"),
    ("shac", "SHAC, tuned defaults (64 envs, 32-step windows, 4 critic passes)", "SHAC"),
    ("apg", "APG, tuned defaults (256 envs, 32-step windows)", "APG"),
)


def _swingup2() -> tuple[dict, list[tuple[str, str, dict]]]:
    """(double_swingup.json, [(method, short name, policy)]), its agents checked against
    SWINGUP2_POLICIES."""
    report = load(SWINGUP2)
    agents = [p["agent"] for p in report["policies"]]
    if agents != [a for a, _, _ in SWINGUP2_POLICIES]:
        raise ValueError(f"{SWINGUP2} has policies of {agents}: update SWINGUP2_POLICIES")
    named = zip(SWINGUP2_POLICIES, report["policies"], strict=True)
    return report, [(method, short, p) for (_, method, short), p in named]


@renders("double_swingup_table")
def double_swingup_table() -> str:
    """Seed 0's policies on double_swingup, iLQR from random and from PPO's actions, and
    the zero action."""
    report, policies = _swingup2()
    rows = [
        [
            method,
            f"{_env_steps(p['env_steps'])} env steps",
            f"{p['return_mean']:.1f}",
            f"{p['success']:.2f}",
            f"{p['last_second_median_pole1_angle']:.2f}, "
            f"{p['last_second_median_pole2_angle']:.2f} rad; "
            f"{p['last_second_median_abs_x']:.3f} m",
        ]
        for method, _, p in policies
    ]
    r, warm = report["result"], report["result"]["warm_start"]
    n, its = r["starts"], r["iterations"]
    upright = lambda e: f"{round(e['ever_upright'] * n)} of {n} pass through upright"
    rows += [
        [
            f"iLQR, tracked ({n} starts, the better of {r['restarts']} random initial action "
            f"sequences, {its} iterations)",
            "", f"{r['return_mean']:.1f}", f"{r['success']:.2f}", upright(r),
        ],
        [
            f"PPO's tuned policy on those {n} starts",
            "", f"{warm['policy_return_mean']:.1f}", f"{warm['policy_success']:.2f}", "",
        ],
        [
            f"iLQR from PPO's actions on each of those starts, tracked ({its} iterations)",
            "", f"{warm['return_mean']:.1f}", f"{warm['success']:.2f}", upright(warm),
        ],
        ["zero action", "", f"{r['zero_action_return_mean']:.1f}", "-", ""],
    ]  # fmt: skip
    header = [
        "method", "budget", "return", "success",
        "pole 1, pole 2 from upright; |x| (last second, medians)",
    ]  # fmt: skip
    return f"{measured(report)}.\n\n" + table(header, rows, "lrrrl")


@renders("double_swingup_ilqr")
def double_swingup_ilqr() -> str:
    """What iLQR does on double_swingup, from random actions and from PPO's."""
    r = load(SWINGUP2)["result"]
    warm, n = r["warm_start"], r["starts"]
    every = max(1, r["iterations"] // 10)  # cost_history_median's sampling
    costs = r["cost_history_median"]
    flat = next(i for i in range(len(costs)) if len(set(costs[i:])) == 1) * every
    count = lambda e, key: round(e[key] * n)
    better = "raises" if warm["return_mean"] > warm["policy_return_mean"] else "does not raise"
    return (
        f"from random initial actions stops improving within {flat} iterations, at a local "
        f"optimum too, {count(r, 'ever_upright')} of its {n} starts passing through upright. "
        f"Started from the tuned PPO policy's actions, it {better} the return: "
        f"{warm['return_mean']:.1f} against the policy's {warm['policy_return_mean']:.1f} on "
        f"the same {n} starts, and {count(warm, 'ever_upright')} of the {n} starts swing both "
        f"poles up. It holds them within 0.1 rad through the last second on "
        f"{count(warm, 'success')} of the {n}"
    )


GRADIENT_HORIZONS = ("8", "32", "100")


@renders("double_swingup_gradients")
def double_swingup_gradients() -> str:
    """gradient_diagnostics of each trained double_swingup policy."""
    report, policies = _swingup2()
    rows = []
    for _, short, p in policies:
        g = p["gradients"]
        rows.append(
            [
                f"{short}, {_env_steps(p['env_steps'])}",
                " / ".join(_growth(g[h]["grad_norm"]) for h in GRADIENT_HORIZONS),
                " / ".join(f"{g[h]['snr']:.2f}" for h in GRADIENT_HORIZONS),
                " / ".join(f"{g[h]['lyapunov_per_s']:+.1f}" for h in GRADIENT_HORIZONS[1:])
                + " 1/s",
            ]
        )
    at = lambda hs: " / ".join(hs)
    header = [
        "policy",
        f"|grad| at H = {at(GRADIENT_HORIZONS)}",
        f"SNR at H = {at(GRADIENT_HORIZONS)}",
        f"Lyapunov exponent at H = {at(GRADIENT_HORIZONS[1:])}",
    ]
    return f"{measured(report)}.\n\n" + table(header, rows, "lrrr")


def _at(policies: list, key) -> str:
    """'71 (SHAC), 2.1e7 (APG) and 147 (PPO tuned)': `key(policy)` of each policy."""
    return _and([f"{key(p)} ({short})" for _, short, p in policies])


@renders("double_swingup_windows")
def double_swingup_windows() -> str:
    """The gradient over 32-step windows at each trained policy: its norm, SNR and the
    closed loop's exponent."""
    _, policies = _swingup2()
    g = lambda p: p["gradients"]["32"]
    norms = _at(policies, lambda p: _growth(g(p)["grad_norm"]))
    snrs = _at(policies, lambda p: f"{g(p)['snr']:.2f}")
    rates = _at(policies, lambda p: f"{g(p)['lyapunov_per_s']:+.1f} 1/s")
    return (
        f"of norm {norms}, with an SNR of {snrs} across the 32 starts, and every closed "
        f"loop's exponent is positive ({rates})"
    )


@renders("double_swingup_ends")
def double_swingup_ends() -> str:
    """Where each trained policy of seed 0 leaves the double swing-up: return, success, the
    poles' angles and the cart over the last second."""
    report, policies = _swingup2()
    ends = [
        f"{short} ends after {_env_steps(p['env_steps'])} env steps with a return of "
        f"{p['return_mean']:.0f} and a success of {p['success']:.2f}, pole 1 "
        f"{p['last_second_median_pole1_angle']:.2f} rad and pole 2 "
        f"{p['last_second_median_pole2_angle']:.2f} rad from upright, the cart "
        f"{p['last_second_median_abs_x']:.2f} m from the centre"
        for _, short, p in policies
    ]
    hanging = report["result"]["zero_action_return_mean"]
    return "; ".join(ends) + f" (hanging still scores {hanging:.0f}, upright and still 0)"
