"""Measured results say where they came from: every JSON a benchmark or study writes
(through bench/machine_info.write_report) holds the command, the commit and whether the
tree was clean, the date, the machine and the versions."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import jax

ROOT = Path(__file__).resolve().parents[1]


def test_a_report_records_its_command_commit_date_machine_and_versions(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "bench"))
    monkeypatch.setattr(sys, "argv", [str(ROOT / "bench" / "seeds.py"), "--pairs", "apg:balance"])
    import machine_info

    out = tmp_path / "result.json"
    machine_info.write_report(out, {"results": {"x": 1}})
    report = json.loads(out.read_text())
    assert list(report) == ["provenance", "results"] and report["results"] == {"x": 1}
    found = report["provenance"]
    assert found["command"] == "python bench/seeds.py --pairs apg:balance"
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    assert found["commit"] == head and isinstance(found["clean"], bool)
    assert found["date"].endswith("+00:00") and found["date"][:4].isdigit()
    assert found["machine"]["cores"] >= 1 and found["machine"]["cpu"]
    assert found["machine"]["accelerator"] is None or jax.default_backend() != "cpu"
    assert found["versions"]["jax"] == jax.__version__ and "gymnax" in found["versions"]


def test_a_changed_number_in_a_result_makes_its_page_stale(monkeypatch, tmp_path):
    """bench/render.py renders README.md's results from their JSON: the page as committed is
    what the JSON renders, and the same results with one figure moved (the simulator's
    headline speed) render a page that differs, in that block and no other."""
    monkeypatch.syspath_prepend(str(ROOT / "bench"))
    import rendering  # noqa: F401  (registers every renderer)
    from rendering import core, simulator

    readme = (ROOT / "README.md").read_text()
    assert core.rendered(readme)[1:] == ([], [])
    for folder in ("bench/results", "studies/results"):
        shutil.copytree(ROOT / folder, tmp_path / folder)
    moved = json.loads((ROOT / simulator.SIM).read_text())
    for row in moved["rows"]:
        if (row["impl"], row["policy"], row["reduce"]) == ("rlcart VecEnv/all", "lqr", "acc"):
            row["msteps_per_s"] *= 1.1
    (tmp_path / simulator.SIM).write_text(json.dumps(moved))
    monkeypatch.setattr(core, "DATA", tmp_path)
    assert core.rendered(readme)[1:] == (["results"], [])


def test_every_result_on_record_says_where_it_came_from(monkeypatch):
    """Every JSON under bench/results and studies/results holds the command, the commit,
    the date, the machine and the versions (bench/render.py refuses to render one that
    does not)."""
    monkeypatch.syspath_prepend(str(ROOT / "bench"))
    from rendering import core

    found = sorted((ROOT / "bench" / "results").rglob("*.json"))
    found += sorted((ROOT / "studies" / "results").rglob("*.json"))
    assert found
    missing = []
    for path in found:
        recorded = json.loads(path.read_text()).get("provenance", {})
        lacking = [key for key in core.PROVENANCE if key not in recorded]
        if lacking:
            missing.append(f"{path.relative_to(ROOT)}: no {', '.join(lacking)}")
    assert not missing, "\n".join(missing)
