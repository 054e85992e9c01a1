"""``skytether pareto`` and ``skytether reproduce tables`` end to end, as a user runs
them: a subprocess of the console entry, files written and read back."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import pytest

from tests.test_guidance import small

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str, timeout: float = 600.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "services.cli.main", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _png(path: Path) -> None:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    h, w = mpimg.imread(path).shape[:2]
    assert h > 200 and w > 200


def test_pareto_traces_the_trade_off_against_the_flyable_envelope(tmp_path: Path) -> None:
    """A 300 m mission whose straight line runs outside coverage and a station to the north:
    time-first weights fly straight and disconnected, connectivity-first ones go round through
    coverage. 11 weights, the envelopes and the plot."""
    req = small(zones=[(200.0, 170.0, 25.0)], stations=[(200.0, 320.0, 100.0),
                                                         (60.0, 200.0, 40.0)])
    mission = tmp_path / "mission.json"
    mission.write_text(req.model_dump_json())
    out = tmp_path / "pareto"
    r = _cli("pareto", str(mission), "--presets", "skytether", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc == json.loads((out / "pareto.json").read_text())
    runs = doc["runs"]["skytether"]
    assert len(runs) == 11
    assert [x["w_target"] for x in runs] == sorted(x["w_target"] for x in runs)
    assert all(x["reached"] and x["nfz_incursions"] == 0 for x in runs)
    time_first, link_first = runs[-1], runs[0]
    assert time_first["flight_time_s"] < link_first["flight_time_s"]
    assert link_first["disconnection_time_s"] < time_first["disconnection_time_s"]
    fly = doc["flyable_envelope"]
    least = [p for p in fly["points"] if p["source"] == "least_time"]
    assert len(least) == 1
    assert least[0]["flight_time_s"] == pytest.approx(min(fly["flight_time_s"]))
    hull_d = fly["disconnection_time_s"]
    assert all(a >= b for a, b in itertools.pairwise(hull_d))
    # the time-first flight is no faster than the least-time one, and within 2 % of it
    assert (least[0]["flight_time_s"] - 0.05 <= time_first["flight_time_s"]
            <= 1.02 * least[0]["flight_time_s"])
    _png(out / "pareto.png")


def test_reproduce_tables_writes_the_papers_tables_beside_ours(tmp_path: Path) -> None:
    """The default map, both winds, Steps 1–3, the `skytether` preset (the `paper` preset takes
    ~1 min a case: `benchmarks/sweep.py --paper-steps` measures it)."""
    out = tmp_path / "tables"
    r = _cli("reproduce", "tables", "--out", str(out), "--maps", "0", "--presets", "skytether",
             "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary == json.loads((out / "tables.json").read_text())
    t3, t4 = summary["tables"]["table3"], summary["tables"]["table4"]
    assert t3["yildiz_keskin"] == {"disconnection_s": [13.9, 27.25, 32.6],
                                   "flight_s": [59.1, 57.6, 57.2]}
    assert t4["yildiz_keskin"] == {"disconnection_s": [23.9, 30.5, 31.25],
                                   "flight_s": [70.6, 69.0, 68.7]}
    assert "paper" not in t3
    for t in (t3, t4):
        sky = t["skytether"]
        assert sky["reached"] == [True, True, True] and sky["incursions"] == [0, 0, 0]
        # the paper's trend: connectivity-first (Step 1) disconnects less and flies longer
        assert sky["disconnection_s"][0] < sky["disconnection_s"][2]
        assert sky["flight_s"][0] > sky["flight_s"][2]
    goals = summary["goals"]
    assert goals["skytether_cases"] == 6 and goals["skytether_arrival_rate"] == 1.0
    assert goals["better_than_paper_cases"] == 0
    md = (out / "tables.md").read_text()
    assert "Table 3 equivalent" in md and "| Yildiz & Keskin: disconnection (s) | 13.9" in md
    for name in ("figure2_skytether.png", "figure3_skytether.png"):
        _png(out / name)


def test_reproduce_tables_refuses_an_unknown_preset_in_one_line(tmp_path: Path) -> None:
    r = _cli("reproduce", "tables", "--out", str(tmp_path), "--maps", "0", "--presets",
             "skytether,fast", timeout=120.0)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--presets" in lines[0] and "'fast'" in lines[0]
    assert not (tmp_path / "tables.json").exists()
