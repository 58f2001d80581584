"""The simulator's speed (bench/sim_throughput.py), the Gymnasium adapter's
(bench/adapter_throughput.py) and the devices' (bench/train_bench.py on both devices)."""

from __future__ import annotations

from collections.abc import Callable

from rendering.core import _msteps, _ratio, _span, load, measured, renders, table

SIM = "bench/results/sim_throughput.json"
SIM_ENVS = 4096  # the size the pages quote
SIM_POLICIES = ("lqr", "lean_rate", "naive", "two_obs", "right")


def _sim() -> tuple[dict, Callable[..., float | None]]:
    """(the report, speed(reduce, policy, num_envs, impl) -> M env steps/s or None)."""
    report = load(SIM)
    keyed = {(r["reduce"], r["policy"], r["num_envs"], r["impl"]): r for r in report["rows"]}

    def speed(reduce, policy, num_envs, impl):
        row = keyed.get((reduce, policy, num_envs, impl))
        return None if row is None else row["msteps_per_s"]

    def kernels(reduce, policy, num_envs, impl):
        return keyed.get((reduce, policy, num_envs, impl), {}).get("kernels_per_step")

    speed.kernels = kernels
    return report, speed


def sim_figures(speed, reduce: str, policy: str, num_envs: int) -> dict:
    """The figures of one (reduce, policy, size) group of the simulator's rows: each way's
    speed, the best rlcart row (the rollout where it sums over envs on every step) over
    Gymnasium's, and the two cores over the faster one-device row."""
    get = lambda impl: speed(reduce, policy, num_envs, impl)
    ways = {
        "all": get("rlcart VecEnv/all"),
        "rollout_all": get("rlcart rollout/all"),
        "one": get("rlcart VecEnv"),
        "rollout_one": get("rlcart rollout"),
        "jax": get("rlcart VecEnv/jax"),
        "vmap": get("rlcart vmap(step)"),
        "gymnax": get("gymnax"),
        "gymnasium": get("gymnasium"),
    }
    best = ways["rollout_all"] if reduce == "sum" and ways["rollout_all"] else ways["all"]
    one = max((v for v in (ways["one"], ways["rollout_one"]) if v), default=None)
    ways["over_gymnasium"] = best / ways["gymnasium"] if best and ways["gymnasium"] else None
    ways["over_one"] = best / one if best and one else None
    return ways


@renders("sim_table")
def sim_table() -> str:
    """docs/throughput.md's table: every policy and reduction at SIM_ENVS envs."""
    report, speed = _sim()
    cell = lambda v, f=_msteps: "-" if v is None else f(v)
    rows = []
    for reduce in ("acc", "sum"):
        for policy in SIM_POLICIES:
            f = sim_figures(speed, reduce, policy, SIM_ENVS)
            kernels = [
                speed.kernels(reduce, policy, SIM_ENVS, i)
                for i in ("rlcart VecEnv", "rlcart rollout")
            ]
            rows.append(
                [reduce, policy]
                + [
                    cell(f[k])
                    for k in (
                        "all",
                        "rollout_all",
                        "one",
                        "rollout_one",
                        "jax",
                        "vmap",
                        "gymnax",
                        "gymnasium",
                    )
                ]
                + [cell(f["over_gymnasium"], _ratio), cell(f["over_one"], _ratio)]
                + ["/".join(str(k) for k in kernels if k) or "-"]
            )
    header = [
        "reduce", "policy", "rlcart, 2 cores", "`rollout`, 2 cores", "rlcart, 1 device",
        "`rollout`, 1 device", "JAX step, 1 device", "`vmap(env.step)`", "gymnax",
        "Gymnasium vector", "best / Gymnasium", "2 cores / best 1 device", "kernels per step",
    ]  # fmt: skip
    caption = f"M env steps/s at {SIM_ENVS:,} envs; {measured(report)}."
    return caption + "\n\n" + table(header, rows, "ll" + "r" * 11)


@renders("sim_headline")
def sim_headline() -> str:
    """The README's simulator row: the fastest way at SIM_ENVS envs under the LQR policy
    against the anchors of the same run."""
    report, speed = _sim()
    f = sim_figures(speed, "acc", "lqr", SIM_ENVS)
    return (
        f"| simulator, CartPole-v1, {SIM_ENVS:,} envs, LQR policy | {_msteps(f['all'])} M env "
        f"steps/s ({_ratio(f['over_gymnasium'])} Gymnasium's) | gymnax {_msteps(f['gymnax'])} M, "
        f"Gymnasium's vector env {_msteps(f['gymnasium'])} M | {measured(report)} |"
    )


@renders("sim_policies")
def sim_policies() -> str:
    """The policies and their mean episode lengths at SIM_ENVS envs (the native rows)."""
    report, _ = _sim()
    words = {
        "lqr": "`lqr`",
        "lean_rate": "`lean_rate`",
        "naive": "`naive` (push towards the lean)",
        "two_obs": "`two_obs` (x_dot + theta, uneven)",
        "right": "`right` (always push right)",
    }
    lengths = {}
    for r in report["rows"]:
        if r["impl"] == "rlcart VecEnv" and r["num_envs"] == SIM_ENVS and r["reduce"] == "acc":
            lengths[r["policy"]] = r["num_envs"] * r["steps"] / max(r["episodes"], 1)
    return ", ".join(f"{words[p]} {lengths[p]:.3g}" for p in SIM_POLICIES if p in lengths)


@renders("sim_fast_path")
def sim_fast_path() -> str:
    """The fast path's speed: VecEnv on every core at SIM_ENVS envs, LQR policy."""
    _, speed = _sim()
    return f"{_msteps(speed('acc', 'lqr', SIM_ENVS, 'rlcart VecEnv/all'))} M steps/s"


@renders("sim_native_over_jax")
def sim_native_over_jax() -> str:
    """The native step over the JAX step on one device, across the policies (acc rows),
    at SIM_ENVS envs and at the largest size measured."""
    report, speed = _sim()
    sizes = sorted({r["num_envs"] for r in report["rows"]})
    spans = []
    for n in (SIM_ENVS, sizes[-1]):
        ratios = [
            speed("acc", p, n, "rlcart VecEnv") / speed("acc", p, n, "rlcart VecEnv/jax")
            for p in SIM_POLICIES
        ]
        spans.append(f"{_span(ratios, _ratio)} at {n:,} envs")
    return "; ".join(dict.fromkeys(spans))


@renders("sim_kernels")
def sim_kernels() -> str:
    """Kernels per step of the native and the JAX one-device loops (acc rows)."""
    _, speed = _sim()
    count = lambda impl: [speed.kernels("acc", p, SIM_ENVS, impl) for p in SIM_POLICIES]
    fmt = lambda v: f"{v:.0f}"
    native, jax_step = (_span(count(impl), fmt) for impl in ("rlcart VecEnv", "rlcart VecEnv/jax"))
    return f"{native} kernels per step against {jax_step}"


@renders("sim_short_episodes")
def sim_short_episodes() -> str:
    """The native one-device speed of the policies whose episodes last about 10 steps, as a
    share of the LQR policy's (500-step episodes)."""
    _, speed = _sim()
    full = speed("acc", "lqr", SIM_ENVS, "rlcart VecEnv")
    shares = [speed("acc", p, SIM_ENVS, "rlcart VecEnv") / full for p in ("two_obs", "right")]
    return _span([100 * v for v in shares], lambda v: f"{v:.0f}%")


@renders("sim_sum")
def sim_sum() -> str:
    """Summing over envs on every step across two cores: the scan around step against
    VecEnv.rollout, and the rollout over the faster one-device row (sum rows)."""
    _, speed = _sim()
    groups = [sim_figures(speed, "sum", p, SIM_ENVS) for p in SIM_POLICIES]
    scan = _span([g["all"] for g in groups], _msteps)
    rollout = _span([g["rollout_all"] for g in groups], _msteps)
    over = _span([g["over_one"] for g in groups], _ratio)
    return (
        f"a scan around `VecEnv.step` ran at {scan} M steps/s, `VecEnv.rollout` at {rollout} M "
        f"({over} the faster one-device row)"
    )


@renders("sim_cores")
def sim_cores() -> str:
    """Two cores over one device (the native step, acc rows) at each size measured."""
    report, speed = _sim()
    sizes = sorted({r["num_envs"] for r in report["rows"]})
    parts = []
    for n in sizes:
        ratios = [
            speed("acc", p, n, "rlcart VecEnv/all") / speed("acc", p, n, "rlcart VecEnv")
            for p in SIM_POLICIES
        ]
        parts.append(f"{_span(ratios, _ratio)} at {n:,} envs")
    return ", ".join(parts)


# --- the Gymnasium adapter (bench/adapter_throughput.py) ---------------------------------

ADAPTER = "bench/results/adapter_throughput.json"


def _rate(value: float) -> str:
    """Steps per second: '41 k', '1.7 M'."""
    return f"{value / 1e6:.2g} M" if value >= 1e6 else f"{value / 1e3:.0f} k"


@renders("adapter_table")
def adapter_table() -> str:
    """docs/seeing.md's table: the adapters' env steps/s against Gymnasium's own CartPole
    (and its `sync` vector env where measured), medians."""
    report = load(ADAPTER)
    keyed = {(r["kind"], r["impl"], r["num_envs"]): r["steps_per_s"] for r in report["rows"]}
    rows = []
    for kind, num_envs in sorted(
        {(k, n) for k, _, n in keyed}, key=lambda kn: (kn[0] != "single", kn[1])
    ):
        ours, theirs = (
            keyed.get((kind, "rlcart", num_envs)),
            keyed.get((kind, "gymnasium", num_envs)),
        )
        sync = keyed.get((kind, "sync", num_envs))
        rows.append(
            [
                "`gym.make`" if kind == "single" else "`gym.make_vec`",
                f"{num_envs:,}",
                _rate(ours),
                _rate(theirs),
                "-" if sync is None else _rate(sync),
                _ratio(ours / theirs),
            ]
        )
    header = [
        "",
        "envs",
        "rlcart adapter",
        "Gymnasium CartPole",
        "Gymnasium `sync`",
        "adapter / Gymnasium",
    ]
    caption = f"Env steps/s, medians of {report['args']['repeats']}; {measured(report)}."
    return caption + "\n\n" + table(header, rows, "lrrrrr")
