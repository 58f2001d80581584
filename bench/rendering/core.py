"""What every renderer shares: the block markers, the registry (`renders`), `load` (a
result JSON, refused without the provenance bench/machine_info.write_report records), the
caption of a table (`measured`: its machine, date and command), markdown tables and the
number formats, and `rendered` (a page with its blocks rendered again)."""

from __future__ import annotations

import json
import re
import shlex
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"<!-- rendered: (\w+) -->(.*?)<!-- end: \1 -->", re.S)
PROVENANCE = ("command", "commit", "clean", "date", "machine", "versions")
DATA = ROOT  # where `load` reads results from: the project's root (a test points it elsewhere)

RENDERERS: dict[str, Callable[[], str]] = {}


def renders(name: str):
    """Register the decorated function as the renderer of the blocks called `name`."""

    def register(fn: Callable[[], str]) -> Callable[[], str]:
        if name in RENDERERS:  # one block name, one renderer: a second would replace it
            raise ValueError(f"two renderers for block {name!r}")
        RENDERERS[name] = fn
        return fn

    return register


def load(relative: str) -> dict:
    """The result JSON at `relative` (from the project's root), refused (ValueError) unless
    it records its provenance."""
    report = json.loads((DATA / relative).read_text())
    missing = [k for k in PROVENANCE if k not in report.get("provenance", {})]
    if missing:
        raise ValueError(
            f"{relative} has no provenance ({', '.join(missing)}): rerun the command that "
            "makes it (bench/machine_info.write_report records where a result came from)"
        )
    return report


def where(report: dict) -> str:
    """'AMD EPYC, 2 cores, 2026-12-24': the machine and the date of a report."""
    found = report["provenance"]
    machine = found["machine"]
    place = f"{machine['cpu']}, {machine['cores']} cores"
    if machine.get("accelerator"):
        place += f", {machine['accelerator']}"
    return f"{place}, {found['date'][:10]}"


def _shown(word: str) -> str:
    """A command's word as a page shows it: an absolute path by its last three parts (a
    checkout or an environment on the machine that measured it), the same wherever the
    page is rendered."""
    parts = Path(word).parts
    if not word.startswith("/") or len(parts) <= 4:
        return word
    return ".../" + "/".join(parts[-3:])


def command(report: dict) -> str:
    """A report's command as a page shows it: absolute paths cut (`_shown`), and a run of
    more than three paths in a row as its first and how many there are."""
    words, shown, run = shlex.split(report["provenance"]["command"]), [], []
    for word in [*words, ""]:  # "" ends the last run of paths
        if word.startswith("/"):
            run.append(word)
            continue
        if len(run) > 3:
            shown.append(f"{shlex.quote(_shown(run[0]))} ... ({len(run)} paths)")
        else:
            shown += [shlex.quote(_shown(w)) for w in run]
        run = []
        if word:
            shown.append(shlex.quote(word))
    return f"`{' '.join(shown)}`"


def measured(report: dict) -> str:
    """'AMD EPYC, 2 cores, 2026-12-24: `python bench/...`': where a table's figures were
    measured, said once per table."""
    return f"{where(report)}: {command(report)}"


def sources_caption(reports: list[dict]) -> str:
    """One sentence naming the machine and date of every report, said once where they
    share them."""
    places = list(dict.fromkeys(where(r) for r in reports))
    if len(places) == 1:
        return f"Measured on {places[0]}."
    return "Measured on " + "; ".join(places) + "."


def table(header: list[str], rows: list[list[str]], align: str | None = None) -> str:
    """A markdown table; `align` has one character per column, "l" or "r" (default l)."""
    align = align or "l" * len(header)
    rule = ["---:" if a == "r" else "---" for a in align]
    escape = lambda cells: [c.replace("|", "\\|") for c in cells]
    lines = [escape(header), rule, *(escape(row) for row in rows)]
    return "\n".join("| " + " | ".join(cells) + " |" for cells in lines)


def _first_clause(doc: str | None) -> str:
    """A docstring's first clause: up to its first ': ' or '. ', on one line."""
    text = " ".join((doc or "").split())
    return re.split(r"(?<=[^.]): |\. ", text, maxsplit=1)[0].rstrip(".")


def _number(value: float) -> str:
    return f"{value:g}"


def _span(values, fmt: Callable[[float], str]) -> str:
    """'1.5-1.7x': the smallest and the largest of `values` as `fmt` writes them (one figure
    when they write alike)."""
    low, high = fmt(min(values)), fmt(max(values))
    if low == high:
        return low
    if low.startswith("-"):
        return f"{low} to {high}"
    unit = re.search(r"[^\d.,]*$", low)[0]  # '1.5x' and '1.7x' -> '1.5-1.7x'
    return f"{low.removesuffix(unit)}-{high}" if unit and high.endswith(unit) else f"{low}-{high}"


def _ratio(value: float) -> str:
    return f"{value:.2f}x" if value < 10 else f"{value:.1f}x"


def _msteps(value: float) -> str:
    return f"{value:,.0f}" if value >= 10 else f"{value:.1f}"


def _seconds(value: float) -> str:
    return f"{value:.1f} s"


def _env_steps(value: float) -> str:
    """'0.29 M', '1.47 M', '20.5 M'; '50 k' below 0.1 M."""
    if value < 1e5:
        return f"{value / 1e3:.0f} k"
    return f"{value / 1e6:.2f} M" if value < 1e6 else f"{value / 1e6:.3g} M"


def _never(value: float | None, fmt: Callable[[float], str]) -> str:
    return "never" if value is None else fmt(value)


def _growth(value: float) -> str:
    """'4.6', '89', '152', '3.7e3', '1.3e-3', '0': a Jacobian's norm or a gradient's."""
    if value == 0:
        return "0"
    if 0.01 <= value < 1e3:
        return f"{value:.0f}" if value >= 100 else f"{value:.2g}"
    mantissa, exponent = f"{value:.1e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def _error(value: float) -> str:
    """'2.9e-3' below 0.1, else two significant figures ('0.17', '2.1', '17')."""
    if value >= 0.1:
        return f"{value:.2g}"
    mantissa, exponent = f"{value:.1e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def rendered(text: str) -> tuple[str, list[str], list[str]]:
    """`text` with every block rendered again, the names of the blocks that changed, and
    'NAME: why' for each block whose data was refused (that block is left as it was)."""
    changed, refused = [], []

    def render(match: re.Match) -> str:
        name, old = match[1], match[2]
        if name not in RENDERERS:
            raise ValueError(f"no renderer for block {name!r}; known: {', '.join(RENDERERS)}")
        try:
            body = RENDERERS[name]()
        except (ValueError, KeyError, FileNotFoundError) as error:
            refused.append(f"{name}: {error}")
            return match[0]
        new = f"\n{body}\n" if old.startswith("\n") else body
        if new != old:
            changed.append(name)
        return f"<!-- rendered: {name} -->{new}<!-- end: {name} -->"

    return BLOCK.sub(render, text), changed, refused
