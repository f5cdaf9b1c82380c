"""Every README figure that has a committed artefact matches it to the digits printed
(issue 12 B): a figure that moves must move in both places.

The artefacts are JSON files under ``experiments/results/`` written by the scripts in
``experiments/`` (each with its date, commit, machine and package versions). This test
reads the README and the JSON only; it runs nothing.
"""

import json
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
RESULTS = ROOT / "experiments" / "results"


def _artefact(name):
    doc = json.loads((RESULTS / name).read_text())
    prov = doc["provenance"]
    for key in ("date", "commit", "machine", "versions"):
        assert prov.get(key), f"{name}: provenance lacks {key}"
    return doc


def _printed(text: str) -> tuple[float, int]:
    """A figure as printed (unicode minus, bold marks allowed) and its decimals."""
    text = text.replace("**", "").replace("−", "-").strip()
    decimals = len(text.split(".")[1]) if "." in text else 0
    return float(text), decimals


def _same(text: str, value: float, scale: float = 1.0) -> bool:
    printed, d = _printed(text)
    return f"{value / scale:.{d}f}" == f"{printed:.{d}f}"


def _section(title: str) -> str:
    start = README.index(title)
    end = README.find("\n## ", start + 1)
    return README[start:end if end > 0 else None]


def test_paper_cases_table_matches_its_artefact():
    doc = _artefact("paper_cases.json")["cases"]
    rows = re.findall(
        r"^\| ([ABC]) \(.*?\) \| ([\d.]+) m/s² \| ([−\-*\d.]+) / ([−\-*\d.]+) kN \|",
        _section("## The paper's cases"), flags=re.M,
    )
    assert [r[0] for r in rows] == ["A", "B", "C"], rows
    for case, peak, t1, t2 in rows:
        m = doc[case]
        assert _same(peak, m["car2_peak_acceleration"]), (case, peak)
        assert _same(t1, m["wire1_min_tension"], 1e3), (case, t1)
        assert _same(t2, m["wire2_min_tension"], 1e3), (case, t2)


def test_tension_only_case_a_matches_its_artefact():
    doc = _artefact("paper_cases.json")["tension_only_A"]
    text = " ".join(_section("## Drive sizing").split())
    m = re.search(
        r"wire 2 is slack in (\d+) intervals, ([\d.]+) s in all .*?the first from "
        r"([\d.]+) s to ([\d.]+) s\. Its force never goes below zero \(minimum "
        r"([\d.]+) N.*?Car 2 still peaks at ([\d.]+) m/s²", text)
    assert m, "the tension-only case A sentence changed: update this test"
    n, total, first0, first1, fmin, peak = m.groups()
    assert int(n) == doc["wire2_slack_intervals"]
    assert _same(total, doc["wire2_slack_time_s"])
    assert _same(first0, doc["wire2_first_slack"][0])
    assert _same(first1, doc["wire2_first_slack"][1])
    assert _same(fmin, doc["wire2_min_force"])
    assert _same(peak, doc["car2_peak_acceleration"])


@pytest.mark.parametrize("text,value,ok", [("5.86", 5.8601, True), ("5.86", 5.866, False),
                                           ("**−55.0**", -55.0492, True)])
def test_the_comparison_itself(text, value, ok):
    assert _same(text, value) is ok
