"""Every README figure that has a committed artefact matches it to the digits printed
(issue 12 B): a figure that moves must move in both places.

The artefacts are JSON files under ``experiments/results/`` written by the scripts in
``experiments/`` (each with its date, commit, machine and package versions). This test
reads the README and the JSON only; it runs nothing.
"""

import json
import pathlib
import re

import numpy as np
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


def _tune_options(*argv):
    """``difffun tune ARGV``'s options as the CLI parses and resolves them (its own
    parser and defaults, on purpose)."""
    from difffun._cli import tune as cli_tune
    from difffun._cli.main import _build_parser

    args = _build_parser().parse_args(["tune", *argv])
    cli_tune._check_options(args)
    return args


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


def test_quick_start_comment_matches_its_artefact():
    doc = _artefact("paper_cases.json")["cases"]
    m = re.search(r'sol\.metrics\(\)\["car2_peak_acceleration"\] +# ([\d.]+) m/s²: '
                  r"car 2 shakes", _section("## What it models"))
    assert m, "the quick-start comment changed: update this test"
    assert _same(m[1], doc["A"]["car2_peak_acceleration"])


def test_tension_only_case_a_matches_its_artefact():
    doc = _artefact("paper_cases.json")["tension_only_A"]
    text = " ".join(_section("## Drive sizing").split())
    m = re.search(
        r"wire 2 is slack in (\d+) intervals, ([\d.]+) s in all\b.*?the first from "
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


def _flat(title: str) -> str:
    return " ".join(_section(title).split())


_TUNE_ROW = (r"^\| (case [ABC]|one law, all nine) \| ([\d.]+) m/s² / (\d+) mm[^|]*\| "
             r"([\d.]+) m/s² \| ([\d.]+) m/s² \| \*\*([\d.]+) m/s²\*\* / ([\d.]+) m / "
             r"([\d.]+) kN / ([\d.]+) mm \| (\d+) s \|")


def test_tuning_table_matches_its_artefact():
    doc = _artefact("tune_deceleration.json")
    rows = re.findall(_TUNE_ROW, _section("## Tuning"), flags=re.M)
    assert [r[0] for r in rows] == ["case A", "case B", "case C", "one law, all nine"]
    for name, base, base_res, design, adam, peak, stop, tmin, res, wall in rows:
        r = doc["per_case"][name[-1]] if name.startswith("case") else doc["one_law"]
        assert r["feasible"], name
        checks = [
            (base, r["baseline_worst"]["peak_car_acceleration"], 1.0),
            (base_res, r["baseline_worst"]["residual"], 1e-3),
            (design, r["design_worst"]["peak_car_acceleration"], 1.0),
            (adam, r["before_polish_worst"]["peak_car_acceleration"], 1.0),
            (peak, r["tuned_worst"]["peak_car_acceleration"], 1.0),
            (stop, r["tuned_worst"]["stop_distance"], 1.0),
            (tmin, r["tuned_worst"]["min_tension"], 1e3),
            (res, r["tuned_worst"]["residual"], 1e-3),
            (wall, r["wall_time_s"], 1.0),
        ]
        for text, value, scale in checks:
            assert _same(text, value, scale), (name, text, value / scale)


def _records_its_run(entry: dict, what) -> None:
    """A run's own commit (40 hex digits, ``+dirty`` for uncommitted changes) and UTC
    date, as the study writes them."""
    assert re.fullmatch(r"[0-9a-f]{40}(\+dirty)?", entry.get("commit") or ""), what
    date = entry.get("date") or ""
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", date), what


def test_every_part_of_the_tuning_study_records_its_own_commit():
    # A partial run (--parts 4,5) keeps the other parts' results, computed at other
    # commits: the top-level provenance is the last run's, each part's is its own.
    doc = _artefact("tune_deceleration.json")
    assert set(doc["runs"]) == {"1", "2", "3", "4", "5"}
    for part, run in doc["runs"].items():
        _records_its_run(run, part)


def test_the_capstan_trials_match_their_artefact():
    # The runs that chose the study's part-4 duration and part-5 start: each recording
    # its commit and date; the README's figures are theirs, of feasible runs (also at
    # 1 ms).
    trials = _artefact("tune_deceleration_trials.json")["trials"]
    doc = _artefact("tune_deceleration.json")
    for t in trials:
        assert t["versions"] and t["machine"], t["label"]
        _records_its_run(t, t["label"])
    text = _flat("## Tuning")
    m = re.search(r"at T = ([\d.]+) s \(start ([\d.]+) m, comfort limits from step "
                  r"(\d+)\) and (\d+) steps the same SLP stopped in ([\d.]+) m, still "
                  r"shortening \(([\d.]+) mm over its last ten steps\); at ([\d.]+) s "
                  r"\(start ([\d.]+) m, from step (\d+)\) and (\d+) steps in "
                  r"([\d.]+) m "
                  r"\(`experiments/results/tune_deceleration_trials\.json`\); "
                  r"at ([\d.]+) s the start is ([\d.]+) m "
                  r"\(`tune_deceleration_fixed_T\.json`\)", text)
    assert m, "the capstan trials' sentence changed: update this test"
    for T, start, comfort, n, stop in (m.group(1, 2, 3, 4, 5),
                                       m.group(7, 8, 9, 10, 11)):
        runs = [t for t in trials if t["part"] == 4 and t["T"] == float(T)
                and t["iterations"] == int(n) and t["guard"] == 0.003]
        assert len(runs) == 1 and _same(stop, runs[0]["stop_distance"]), (T, n)
        assert runs[0]["feasible"] and runs[0]["fine_check_feasible"], (T, n)
        assert _same(start, runs[0]["start_distance"]), (T, n)
        assert int(comfort) == runs[0]["comfort_holds_from_step"], (T, n)
        assert runs[0]["stop_distance"] > 13.0
    (first,) = [t for t in trials if t["part"] == 4 and t["T"] == float(m[1])]
    assert _same(m[6], first["last_ten_steps_shortening_m"], 1e-3)
    kept = _artefact("tune_deceleration_fixed_T.json")["shortest_stop_capstan"]
    assert float(m[12]) == kept["stop_duration_s"]
    assert _same(m[13], kept["slp_runs"][0]["start_distance"])
    # shorter T: shorter starts, comfort later
    assert float(m[1]) > float(m[7]) > float(m[12])
    assert float(m[2]) > float(m[8]) > float(m[13]) and int(m[3]) < int(m[9])


def test_one_law_on_the_capstan_matches_its_artefact():
    """Part 5 (df.lowest_peak's defaults): the table row, the sentence with its 1 ms
    / rtol 1e-9 check and issue 14's verdict (≤ 0.31 m/s², met only if the 10 ms
    result and the re-simulation both hold), each stage's steps, and the runs of
    these stages by hand until 2026-12-24 (the fixed-T artefact)."""
    doc = _artefact("tune_deceleration.json")
    part, run = doc["one_law_capstan"], doc["runs"]["5"]
    assert part["on"] == "capstan" and part["feasible"]
    # the part ran lowest_peak's defaults (which the README says it is)
    import inspect

    import difffun as df

    own = inspect.signature(df.lowest_peak).parameters
    for k, v in part["settings"].items():
        d = own[k].default
        assert v == (list(d) if isinstance(d, tuple) else d), k
    text = _flat("## Tuning")
    m = re.search(r"\| one law, all nine, on the capstan \(`--parts 5`\) \| – \| "
                  r"([\d.]+) m/s² \(the start shape\) \| – \| \*\*([\d.]+) m/s²\*\* / "
                  r"([\d.]+) m / ([\d.]+) kN / ([\d.]+) mm \| (\d+) s \|", text)
    assert m, "the capstan one-law row changed: update this test"
    w, f = part["tuned_worst"], part["fine_check"]
    assert _same(m[1], part["start_worst"]["peak_car_acceleration"])
    assert _same(m[2], w["peak_car_acceleration"]) and _same(m[3], w["stop_distance"])
    assert _same(m[4], w["min_tension"], 1e3) and _same(m[5], w["residual"], 1e-3)
    assert _same(m[6], part["wall_time_s"])
    met = (part["feasible"] and part["fine_check_feasible"]
           and max(w["peak_car_acceleration"], f["peak_car_acceleration"]) <= 0.31)
    m = re.search(r"the one law reaches \*\*([\d.]+) "
                  r"m/s²\*\*, and ([\d.]+) m/s² with a "
                  r"([\d.]+) mm residual and a ([\d.]+) m stop at 1 ms / rtol 1e-9 "
                  r"\((feasible|infeasible)\): issue 14's goal for it \(≤ 0\.31 m/s²\) "
                  r"is (met|not met)\. Its first stage \((\d+) weights\) reached "
                  r"([\d.]+) m/s² in (\d+) of its (\d+) SLP steps \(its trust region "
                  r"shrank\), the second \((\d+) weights\) ([\d.]+) m/s² in its (\d+) "
                  r"\(the last (\d+) rejected\); no jerk limit in this problem \(its "
                  r"peak jerk is ([\d.]+) m/s³\)", text)
    assert m, "the capstan one-law sentence changed: update this test"
    assert _same(m[1], w["peak_car_acceleration"])
    assert _same(m[2], f["peak_car_acceleration"]) and _same(m[3], f["residual"], 1e-3)
    assert _same(m[4], f["stop_distance"])
    assert m[5] == ("feasible" if part["fine_check_feasible"] else "infeasible")
    assert m[6] == ("met" if met else "not met")
    h = part["polish_history"]
    planned = part["settings"]["iterations"]  # what the part ran
    for k, (n, peak, steps, of) in enumerate(((m[7], m[8], m[9], m[10]),
                                              (m[11], m[12], m[13], None))):
        hs = [x for x in h if x["stage"] == k]
        stage = part["stages"][k]
        assert int(n) == stage["coefficients"] == hs[0]["coefficients"]
        assert int(n) == part["settings"]["coefficients"][k]
        assert _same(peak, stage["best_feasible_peak"])
        assert int(steps) == stage["steps"] == hs[-1]["iteration"]
        assert int(of or steps) == planned[k]
    assert int(m[9]) < int(m[10])  # stopped early
    assert _same(m[12], w["peak_car_acceleration"])  # the second stage's is kept
    tail = [x for x in h if x["stage"] == 1][-int(m[14]):]
    assert not any(x["accepted"] for x in tail)
    assert [x for x in h if x["stage"] == 1][-int(m[14]) - 1]["accepted"]
    assert _same(m[15], w["peak_jerk"])
    # the study's part 5 is the CLI's --one-law run: the same law to the last digit
    one = _artefact("bench_slp.json")["end_to_end"]["min_peak_defaults"]
    assert w["peak_car_acceleration"] == pytest.approx(one["peak_acceleration"],
                                                       rel=1e-13)
    for k, v in one["fine_1ms_rtol1e-9"].items():
        assert f[k] == pytest.approx(v, rel=1e-12), k
    slp = _artefact("bench_slp.json")["end_to_end"]["defaults"]
    cap = doc["shortest_stop_capstan"]
    m = re.search(r"The study's part 5 is this call and reached the same law, to the "
                  r"last digit, in (\d+) s: its part 4, the same computation as the "
                  r"CLI's shortest stop below, took (\d+) s against the CLI's (\d+) s",
                  text)
    assert m, "the study's part 5 sentence changed: update this test"
    assert _same(m[1], part["wall_time_s"]) and _same(m[2], cap["wall_time_s"])
    assert _same(m[3], slp["wall_s"])
    assert cap["tuned_worst"]["stop_distance"] == pytest.approx(slp["stop_distance_m"],
                                                                rel=1e-13)
    old = _artefact("tune_deceleration_fixed_T.json")
    m = re.search(r"Until 2026-12-24 the study ran these two stages by hand from part "
                  r"4's law of that day stretched to 14 s \(its parts 5 and 6 then: "
                  r"([\d.]+) and ([\d.]+) m/s², in (\d+) "
                  r"and (\d+) s, at ([0-9a-f]{7}), "
                  r"`experiments/results/tune_deceleration_fixed_T\.json`\)", text)
    assert m, "the by-hand stages sentence changed: update this test"
    for got, t, key in ((m[1], m[3], "one_law_capstan"),
                        (m[2], m[4], "one_law_capstan_refit")):
        assert _same(got, old[key]["tuned_worst"]["peak_car_acceleration"]), key
        assert _same(t, old[key]["wall_time_s"]), key
    assert old["runs"]["5"]["commit"].startswith(m[5])
    assert old["runs"]["6"]["commit"].startswith(m[5])


def test_tuning_fine_grid_check_and_shortest_stop_match_their_artefacts():
    import inspect

    import difffun as df

    doc = _artefact("tune_deceleration.json")
    text = _flat("## Tuning")
    m = re.search(r"the per-case peaks are ([\d.]+), ([\d.]+) and ([\d.]+) m/s² and the "
                  r"one law's ([\d.]+) m/s²", text)
    assert m, "the 1 ms check sentence changed: update this test"
    fine = [doc["per_case"][c]["tuned_worst_1ms_rtol1e-9"] for c in "ABC"]
    fine.append(doc["one_law"]["tuned_worst_1ms_rtol1e-9"])
    for got, f in zip(m.groups(), fine, strict=True):
        assert _same(got, f["peak_car_acceleration"]), got
    m = re.search(r"with the same stops and residuals \(the one law's ([\d.]+) mm "
                  r"instead of ([\d.]+)\): .*? between two of them the one law's peak "
                  r"is ([\d.]+)% higher", text)
    assert m, "the 1 ms residual sentence changed: update this test"
    one = doc["one_law"]
    fine_key = "tuned_worst_1ms_rtol1e-9"
    assert _same(m[1], one[fine_key]["residual"], 1e-3)
    assert _same(m[2], one["tuned_worst"]["residual"], 1e-3)
    # "the same stops and residuals" for the others, at the table's precision
    for c in "ABC":
        f, w = doc["per_case"][c][fine_key], doc["per_case"][c]["tuned_worst"]
        assert f"{f['stop_distance']:.3f}" == f"{w['stop_distance']:.3f}", c
        assert f"{1e3 * f['residual']:.2f}" == f"{1e3 * w['residual']:.2f}", c
    assert _same(m[3], 100 * (one[fine_key]["peak_car_acceleration"]
                              / one["tuned_worst"]["peak_car_acceleration"] - 1))
    rows = re.findall(
        r"^\| (car 1|the capstan) \(`--parts (\d)`\) \| (\d+) \| \*\*([\d.]+) m\*\* \| "
        r"([\d.]+) m/s² / ([\d.]+) m/s³ / ([\d.]+) kN / ([\d.]+) mm \| ([\d.]+) m, "
        r"([\d.]+) m/s² / ([\d.]+) m/s³ / ([\d.]+) mm \| (\d+) s \(T = ([\d ands.,]+) "
        r"s(, warm starts)?\) \|$", _section("## Tuning"), flags=re.M)
    assert [r[0] for r in rows] == ["car 1", "the capstan"], rows
    for (on, part, n, stop, acc, jerk, tmin, res, f_stop, f_acc, f_jerk, f_res, wall,
         durs, warm), key in zip(rows, ("shortest_stop", "shortest_stop_capstan"),
                                 strict=True):
        s = doc[key]
        w, f = s["tuned_worst"], s["fine_check"]
        assert s["feasible"] and s["fine_check_feasible"], key
        assert s["on"] == {"car 1": "car1", "the capstan": "capstan"}[on]
        assert int(n) == s["coefficients"]
        assert _same(stop, w["stop_distance"]) and _same(acc, w["peak_car_acceleration"])
        assert _same(jerk, w["peak_jerk"]) and _same(tmin, w["min_tension"], 1e3)
        assert _same(f_stop, f["stop_distance"]) and _same(f_acc, f["peak_car_acceleration"])
        assert _same(f_jerk, f["peak_jerk"]) and _same(wall, s["wall_time_s"])
        # the residual limit of the problem (5 mm) holds, sampled and at 1 ms
        assert _same(res, w["residual"], 1e-3) and _same(f_res, f["residual"], 1e-3)
        assert w["residual"] <= 5e-3 and f["residual"] <= 5e-3, key
        tried = [float(x) for x in re.findall(r"\d+(?:\.\d+)?", durs)]
        assert tried == [T for r in s["slp_runs"] for T in r["durations"]]
        assert bool(warm) == s["settings"]["warm_start"], key
        # the part ran shortest_stop's defaults for the place (the README says so)
        lib = df.stop_settings(s["on"])
        assert {k: v for k, v in s["settings"].items() if k != "dt_save"} == {
            k: list(v) if isinstance(v, tuple) else v for k, v in lib.items()}, key
        assert s["settings"]["dt_save"] == inspect.signature(
            df.shortest_stop).parameters["dt_save"].default
    # the samples and guards the README names are the parts' own
    m = re.search(r"every (\d+) ms and by (\d+)% for the car-1 law .*? every (\d+) ms "
                  r"and by ([\d.]+)% for the capstan law", text)
    assert m, "the samples and guards sentence changed: update this test"
    for (dt, guard), key in zip((m.group(1, 2), m.group(3, 4)),
                                ("shortest_stop", "shortest_stop_capstan"),
                                strict=True):
        got = doc[key]["settings"]
        assert float(dt) / 1e3 == got["dt_save"], key
        assert float(guard) / 100 == pytest.approx(got["guard"], rel=1e-12), key
    # The goal's verdict follows the artefact: the sampled stop and its 1 ms / rtol
    # 1e-9 re-simulation both within 13.0 m, or "not met".
    cap = doc["shortest_stop_capstan"]
    stop = cap["tuned_worst"]["stop_distance"]
    met = stop <= 13.0 and cap["fine_check"]["stop_distance"] <= 13.0
    m = re.search(r"goal is ≤ 13\.0 m: \*\*(not met|met), ([\d.]+) m\*\* by this part "
                  r"\(([\d.]+) m, ([\d.]+) mm (over|under), "
                  r"at T = ([\d.]+) s, the last "
                  r"of the (\w+) durations, each warm-started from the one before: at "
                  r"([\d.]+) s (\d+) of its (\d+) SLP "
                  r"steps were kept, the last one its "
                  r"(\d+)(?:st|nd|rd|th), the comfort "
                  r"limits held from step (\d+) on and "
                  r"the residual limit at every kept step, and its last ten steps "
                  r"shortened the stop by ([\d.]+) mm", text)
    assert m, "the capstan stop's sentence changed: update this test"
    assert (m[1] == "met") == met and (m[5] == "under") == (stop <= 13.0)
    assert m[2] == f"{stop:.3f}" and _same(m[3], stop)
    assert _same(m[4], abs(stop - 13.0), 1e-3)
    (run,) = cap["slp_runs"]
    assert float(m[6]) == float(m[8]) == run["T"] == run["durations"][-1]
    assert _WORDS.get(m[7]) == len(run["durations"])
    kept = [h for h in run["history"] if h["accepted"]]
    iterations = run["history"][-1]["iteration"]
    assert int(m[9]) == len(kept) - 1 and int(m[10]) == iterations
    assert int(m[11]) == kept[-1]["iteration"]
    held = [h["comfort_violation"] <= 1 for h in kept]
    first = held.index(True)
    assert int(m[12]) == kept[first]["iteration"] and all(held[first:])
    assert all(h["residual_violation"] <= 1 for h in kept)
    before = [h for h in kept if h["iteration"] <= iterations - 10][-1]
    assert _same(m[13], before["distance"] - stop, 1e-3)
    an = _artefact("shortest_stop_analysis.json")
    m = re.search(r"The car-1 law stops car 1 in ([\d.]+) m in ([\d.]+) s\.", text)
    assert m, "the car-1 stop sentence changed: update this test"
    assert _same(m[1], an["car1_stop_distance_max"]) and _same(m[2], an["law_duration_s"])
    assert _same(m[2], doc["shortest_stop"]["stop_duration_s"])


def test_the_study_runs_and_part_4s_fixed_T_runs_match_their_artefacts():
    """Today's parts at one commit and their summed time; part 4's runs at one fixed
    T = 9.5 s until 2026-12-24 (2026-12-17 at 369222f, before the SLP's constraint
    generation, vertex rows, Jacobian reuse, the XLA option and the LP retry; and
    2026-12-24 at c1d8a4e), whose figures the Tuning section quotes."""
    old = _artefact("tune_deceleration_before_lp_retry.json")
    fixed = _artefact("tune_deceleration_fixed_T.json")
    new = _artefact("tune_deceleration.json")
    assert old["provenance"]["date"].startswith("2026-12-17")
    text = _flat("## Tuning")
    parts = ([new["per_case"][c] for c in "ABC"]
             + [new[k] for k in ("one_law", "shortest_stop", "shortest_stop_capstan",
                                 "one_law_capstan")])
    m = re.search(r"measured (\d{4}-\d\d-\d\d), all five parts at one commit "
                  r"\(([0-9a-f]{7})\), their times adding up to (\d+) s, in one run",
                  text)
    assert m, "the study's run sentence changed: update this test"
    assert {r["commit"] for r in new["runs"].values()} == {
        new["runs"]["1"]["commit"]} and new["runs"]["1"]["commit"].startswith(m[2])
    assert {r["date"] for r in new["runs"].values()} == {new["runs"]["1"]["date"]}
    assert new["runs"]["1"]["date"].startswith(m[1])  # one run: one start
    assert abs(int(m[3]) - sum(p["wall_time_s"] for p in parts)) < 1
    m = re.search(r"parts 1 to 3 reached every figure "
                  r"of their run of (\d{4}-\d\d-\d\d) "
                  r"at ([0-9a-f]{7}), `tune_deceleration_fixed_T\.json`, to the last "
                  r"digit", text)
    assert m, "the parts 1-3 comparison changed: update this test"
    assert fixed["runs"]["1"]["date"].startswith(m[1])
    for p in "123":
        assert fixed["runs"][p]["commit"].startswith(m[2]), p
    for a, b in ((fixed["per_case"][c], new["per_case"][c]) for c in "ABC"):
        assert a["tuned_worst"] == b["tuned_worst"]
    for key in ("one_law", "shortest_stop"):
        assert fixed[key]["tuned_worst"] == new[key]["tuned_worst"], key
        assert fixed[key]["law"] == new[key]["law"], key
    m = re.search(r"Until 2026-12-24 this part ran one fixed T = ([\d.]+) s from the "
                  r"start shape \((\d+) SLP steps on (\d+) ms samples\): ([\d.]+) m on "
                  r"2026-12-17 in (\d+) s \(`experiments/results/"
                  r"tune_deceleration_before_lp_retry\.json`, "
                  r"at ([0-9a-f]{7}), .*?\) and "
                  r"([\d.]+) m on 2026-12-24 in (\d+) s \(`experiments/results/"
                  r"tune_deceleration_fixed_T\.json`, at ([0-9a-f]{7})\)", text)
    assert m, "the fixed-T runs' sentence changed: update this test"
    o, n = old["shortest_stop_capstan"], fixed["shortest_stop_capstan"]
    for doc, run in ((old, o), (fixed, n)):
        (r,) = run["slp_runs"]
        assert r["T"] == float(m[1]) and r["history"][-1]["iteration"] == int(m[2])
        assert doc["runs"]["4"]["dt_save"] == int(m[3]) / 1e3
    assert _same(m[4], o["tuned_worst"]["stop_distance"])
    assert _same(m[5], o["wall_time_s"])
    assert old["runs"]["4"]["commit"].startswith(m[6])
    assert _same(m[7], n["tuned_worst"]["stop_distance"])
    assert _same(m[8], n["wall_time_s"])
    assert fixed["runs"]["4"]["commit"].startswith(m[9])
    assert n["tuned_worst"]["stop_distance"] > 13.0  # "over the goal"
    m = re.search(r"The two runs' stops agree within ([\d.e-]+) m "
                  r"for (\w+) steps and part at the (\w+); after the first step "
                  r"\(rejected in both\) the later run's trust region halved at step "
                  r"(\d+) instead of step (\d+) .*? set "
                  r"the (\d+) mm between the two is "
                  r"not measured", text)
    assert m, "the fixed-T runs' comparison changed: update this test"
    ho, hn = o["slp_runs"][0]["history"], n["slp_runs"][0]["history"]
    agree = _WORDS.get(m[2])
    assert {"fourth": 4}.get(m[3]) == agree + 1
    gaps = [abs(a["distance"] - b["distance"])
            for a, b in zip(ho[:agree + 2], hn[:agree + 2], strict=True)]
    assert max(gaps[:agree + 1]) < float(m[1]) < gaps[agree + 1]

    def first_rejected(h):
        return next(x["iteration"] for x in h[2:] if not x["accepted"])

    assert not ho[1]["accepted"] and not hn[1]["accepted"]
    assert (int(m[4]), int(m[5])) == (first_rejected(hn), first_rejected(ho))
    gap = n["tuned_worst"]["stop_distance"] - o["tuned_worst"]["stop_distance"]
    assert _same(m[6], gap, 1e-3)


def test_shortest_stop_mechanism_matches_its_artefact():
    an = _artefact("shortest_stop_analysis.json")
    text = _flat("## Tuning")
    w = an["worst_jerk"]
    m = re.search(r"\(binding: ([\d.]+) m/s³ at t = ([\d.]+) s, case ([ABC])\)", text)
    assert m and _same(m[1], w["peak_jerk"]) and _same(m[2], w["t"]) and m[3] == w["case"]
    assert w["t"] < 5.0  # the start's jerk: "at the start ... (binding: ..."
    assert re.search(r"at the start, the capstan's jerk above, which car 2 on its 39 m "
                     r"wire follows \(binding: ", text)
    a, b = (an["worst_jerk_after_5s"][c] for c in "AB")
    m = re.search(r"\(after 5 s: ([\d.]+) m/s³ at t = ([\d.]+) s, case A; case B: "
                  r"([\d.]+) m/s³ at t = ([\d.]+) s\)", text)
    assert m and _same(m[1], a["peak_jerk"]) and _same(m[2], a["t"])
    assert _same(m[3], b["peak_jerk"]) and _same(m[4], b["t"])
    assert max(a["peak_jerk"], b["peak_jerk"]) <= w["peak_jerk"]
    lo, hi = (an["friction_speed_sensitivity"][k] for k in ("0.5", "2"))
    m = re.search(r"with v_ε = ([\d.]+) m/s the same law reaches ([\d.]+) m/s³ \(case "
                  r"([ABC]), (\d+) passengers, car (\d) at t = ([\d.]+) s, the friction "
                  r"release\); with ([\d.]+) m/s, ([\d.]+) m/s³", text)
    assert m, "the regularisation sentence changed: update this test"
    assert _same(m[1], lo["friction_speed"]) and _same(m[2], lo["peak_jerk"])
    assert (m[3], int(m[4]), int(m[5])) == (lo["case"], lo["passengers_1"], lo["car"])
    assert _same(m[6], lo["t"])
    assert _same(m[7], hi["friction_speed"]) and _same(m[8], hi["peak_jerk"])
    m = re.search(r"with 0\.02 m/s, [\d.]+ m/s³ \(case ([ABC]) at t = ([\d.]+) s", text)
    assert m and m[1] == hi["case"] and _same(m[2], hi["t"])


_DRIVE_ROW = (r"^\| ([ABC]) \| (\d+) / (\d+) N m \| ([\d.]+) / ([\d.]+) kW \| ([\d.]+) / "
              r"([\d.]+) kJ \| ([\d.]+) kJ \| ([\d.]+) kN \| ([\d.]+) kN \(([\d.]+)\) \| "
              r"([\d.]+) \|")


def test_drive_table_and_findings_match_their_artefact():
    doc = _artefact("drive_study.json")
    rows = re.findall(_DRIVE_ROW, _section("## Drive sizing"), flags=re.M)
    assert [r[0] for r in rows] == ["A", "B", "C"]
    keys = [("motor_peak_torque", 1.0), ("motor_rms_torque", 1.0), ("peak_power", 1e3),
            ("peak_regenerated_power", 1e3), ("energy_drawn", 1e3),
            ("energy_regenerated", 1e3), ("gear_loss", 1e3),
            ("mesh_peak_tangential_force", 1e3), ("min_tension", 1e3),
            ("min_tension_margin", 1.0), ("safety_factor", 1.0)]
    for case, *texts in rows:
        m = doc["sizing"][case]["polynomial_4567"]
        for text, (key, scale) in zip(texts, keys, strict=True):
            assert _same(text, m[key], scale), (case, key, text)
    text = _flat("## Drive sizing")
    m = re.search(r"relative residual is ([\d.e−-]+) with ρ = 0 and ([\d.e−-]+) with ρ = 6",
                  text)
    bal = doc["sizing"]["balance"]
    assert m and float(m[1]) == float(f"{bal['rho_0']:.1e}")
    assert float(m[2]) == float(f"{bal['rho_6']:.1e}")
    m = re.search(r"worst speed error is ([\d.]+)% \(A\), ([\d.]+)% \(B\) and ([\d.]+)% "
                  r"\(C\), and the car peak accelerations differ from the ideal law's "
                  r"by ([\d.]+)% in A \(car 2\), ([\d.]+)% in B and ([\d.]+)% in C "
                  r"\(the largest differences\)", text)
    assert m, "the PI sentence changed: update this test"
    for got, case in zip(m.groups()[:3], "ABC", strict=True):
        assert _same(got, doc["pi"][case]["speed_error"], 1e-2), case

    def spread(case):
        return max(abs(v["ratio"] - 1) for load in doc["pi"][case]["peaks"].values()
                   for v in load.values())

    assert _same(m[4], spread("A"), 1e-2)
    assert _same(m[5], spread("B"), 1e-2) and _same(m[6], spread("C"), 1e-2)
    sc = doc["energy"]["tuned"]["scenarios"]
    m = re.search(r"car 1 stops within ([\d.]+) cm of the target \(18 m\) in all six, and "
                  r"the lowest wire tension is ([\d.]+) kN\. The worst peak car "
                  r"acceleration of each scenario is ([\d.]+)–([\d.]+) m/s², against "
                  r"([\d.]+)–([\d.]+) m/s²", text)
    assert m, "the energy-shaping sentence changed: update this test"
    worst = [max(r["car1_peak_acceleration"], r["car2_peak_acceleration"]) for r in sc]
    ideal = [max(r["ideal_law_car1_peak_acceleration"],
                 r["ideal_law_car2_peak_acceleration"]) for r in sc]
    assert _same(m[1], max(abs(r["stop_error_m"]) for r in sc), 1e-2)
    assert _same(m[2], min(min(r["wire1_min_tension"], r["wire2_min_tension"])
                           for r in sc), 1e3)
    assert _same(m[3], min(worst)) and _same(m[4], max(worst))
    assert _same(m[5], min(ideal)) and _same(m[6], max(ideal))
    m = re.search(r"the default breaking load, A × 1770 N/mm² = ([\d.]+) MN\.", text)
    assert m, "the breaking-load sentence changed: update this test"
    loads = [doc["sizing"][c]["polynomial_4567"]["breaking_load"] for c in "ABC"]
    assert len(set(loads)) == 1, loads
    assert _same(m[1], loads[0], 1e6)
    m = re.search(r"against ([−\d.]+) kN for the linear wire\)\. Car 2 still peaks at "
                  r"[\d.]+ m/s², against ([\d.]+) m/s²\.", text)
    assert m, "the linear-wire sentence changed: update this test"
    lin = doc["slack"]["linear"]
    assert _same(m[1], lin["wire2_min_tension"], 1e3)
    assert _same(m[2], lin["car2_peak_acceleration"])


def test_identification_figures_match_their_artefact():
    doc = _artefact("identify_wire.json")
    cov = doc["coverage"]
    text = _flat("## Identifying damping")
    m = re.search(r"the largest error over (\d+) noise realisations was ([\d.]+)% "
                  r"\(modulus\), ([\d.]+)% \(wire damping\), ([\d.]+)% \(car damping\) and "
                  r"([\d.]+)% \(rolling friction\), and the 95% intervals held the truth "
                  r"(\d+)–(\d+) times in (\d+)", text)
    assert m, "the identification sentence changed: update this test"
    n, *errs, lo, hi, n2 = m.groups()
    assert int(n) == int(n2) == cov["realisations"]
    names = ("wire_modulus", "wire_damping", "car_damping", "rolling_friction")
    for got, name in zip(errs, names, strict=True):
        assert _same(got, cov["max_abs_error_percent"][name]), name
    assert (int(lo), int(hi)) == (min(cov["covered"].values()), max(cov["covered"].values()))


def test_crane_swings_match_their_artefact():
    import math

    doc = _artefact("crane_study.json")
    m = re.search(r"runs 1, 2 and 3 swing to at most ([\d.]+)°, ([\d.]+)° and ([\d.]+)°",
                  _flat("## The gantry crane"))
    assert m, "the crane sentence changed: update this test"
    for got, run in zip(m.groups(), "123", strict=True):
        assert _same(got, math.degrees(doc["slides"][run]["metrics"]["max_swing"])), run


def _num(text: str) -> float:
    return float(text.replace(",", ""))


def _same_int(text: str, value: float) -> bool:
    return int(text.replace(",", "")) == round(value)


#: Counts the README writes as words.
_WORDS = {"two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8}


def test_throughput_figures_match_their_artefacts():
    doc = _artefact("bench_batch.json")
    text = _flat("## Sweeps at scale")
    fw = doc["batches"]["forward"]["1024"]
    m = re.search(r"batch 1024: ([\d,]+) sims/s adaptive with the default `per_device` "
                  r"dispatch against ([\d,]+) for `vmap\(simulate\)` in the same table row "
                  r"\(([\d.]+)×; by the wall-clock time of the whole `sweep` call, "
                  r"with its host-side planning and table, ([\d,]+) sims/s, "
                  r"([\d.]+)×\), and "
                  r"([\d,]+) sims/s \(([\d,]+) with `spmd`\)", text)
    assert m, "the throughput sentence changed: update this test"
    assert _same_int(m[1], fw["sweep"]["sims_per_s"])
    assert _same_int(m[2], fw["core"]["sims_per_s"])
    assert _same(m[3], fw["sweep"]["sims_per_s"] / fw["core"]["sims_per_s"])
    assert _same_int(m[4], 1024 / fw["sweep"]["wall_s"])
    assert _same(m[5], 1024 / fw["sweep"]["wall_s"] / fw["core"]["sims_per_s"])
    assert _same_int(m[6], doc["dispatch_1024"]["per_device"]["sims_per_s"])
    assert _same_int(m[7], doc["dispatch_1024"]["spmd"]["sims_per_s"])
    disp = doc["dispatch_1024"]
    m = re.search(r"1024 points of the forward stop, ([\d,]+) against ([\d,]+) sims/s "
                  r"with `per_device` \(`bench_batch\.py`; (slower|faster) in each of "
                  r"the (\w+) interleaved rounds\), where the run at dcb6959 measured "
                  r"([\d,]+) against ([\d,]+); one executable instead of (\w+)\.", text)
    assert m, "the spmd bullet changed: update this test"
    a, b = (disp[k]["sims_per_s_all_rounds"] for k in ("spmd", "per_device"))
    assert _WORDS.get(m[4]) == len(a) == len(b)
    sign = {"slower": -1, "faster": 1}[m[3]]
    assert all(sign * (x - y) > 0 for x, y in zip(a, b, strict=True))
    before = _artefact("bench_batch_stacked_signals.json")["dispatch_1024"]
    assert _same_int(m[5], before["spmd"]["sims_per_s"])
    assert _same_int(m[6], before["per_device"]["sims_per_s"])
    assert disp["spmd"]["executables"] == 1
    assert _WORDS.get(m[7]) == disp["per_device"]["executables"]
    assert _same_int(m[1], disp["spmd"]["sims_per_s"])
    assert _same_int(m[2], disp["per_device"]["sims_per_s"])
    m = re.search(r"measured, on 2 CPU devices \([\d-]+, load average ([\d.]+) at its "
                  r"start; artefact", text)
    assert m, "the bench_batch load-average sentence changed: update this test"
    assert _same(m[1], doc["machine"]["load_average_at_start"][0])
    m = re.search(r"the dispatch rows' (\w+) rounds alone span ([\d,]+) to ([\d,]+)\)",
                  text)
    assert m, "the dispatch-rounds sentence changed: update this test"
    rounds = [disp[k]["sims_per_s_all_rounds"] for k in ("per_device", "spmd")]
    assert all(len(r) == _WORDS.get(m[1]) for r in rounds), m[1]
    assert _num(m[2]) == round(min(min(r) for r in rounds), -2)
    assert _num(m[3]) == round(max(max(r) for r in rounds), -2)
    m = re.search(r"\((\d+) flops \+ (\d+) transcendentals per RHS × ([\d,]+) RHS, "
                  r"over the", text)
    assert m, "the flop-count sentence changed: update this test"
    fs = doc["machine_limit"]["forward_sweep"]
    assert _same_int(m[1], fs["rhs_flops"])
    assert _same_int(m[2], fs["rhs_transcendentals"])
    assert _same_int(m[3], fs["rhs_evaluations_per_sim"])
    m = re.search(r"Fixed steps \(0\.1 s\): ([\d,]+) sims/s; the planner ([\d,]+) sims/s "
                  r"\(against ([\d,]+) for `vmap\(plan\)`\); SciPy RK45's loop ([\d.]+) "
                  r"sims/s \(so (\d+)× for the adaptive sweep\), RK45 over 2 processes "
                  r"([\d.]+) \((\d+)×\) and CasADi's `map` over 2 threads ([\d,]+) \((\d+)×\)",
                  text)
    assert m, "the peers sentence changed: update this test"
    pl = doc["batches"]["planner"]["1024"]
    sc, ca = doc["scipy"], doc["casadi"]
    assert _same_int(m[1], fw["sweep_fixed"]["sims_per_s"])
    assert _same_int(m[2], pl["sweep"]["sims_per_s"])
    assert _same_int(m[3], pl["core"]["sims_per_s"])
    assert _same(m[4], sc["forward_RK45_loop"]["sims_per_s"])
    assert _same_int(m[5], doc["ratios"]["forward_1024_sweep_vs_scipy_RK45_loop"])
    assert _same(m[6], sc["forward_RK45_2_processes"]["sims_per_s"])
    assert _same_int(m[7], doc["ratios"]["forward_1024_sweep_vs_scipy_RK45_2_processes"])
    assert _same_int(m[8], ca["forward_map_1024_threads_2"]["sims_per_s"])
    assert _same_int(m[9], doc["ratios"]["forward_1024_sweep_vs_casadi_map"])
    lim = doc["machine_limit"]
    m = re.search(r"limit estimate for this workload is ([\d.e]+) sims/s .*? over the "
                  r"([\d.]+) GFLOP/s of a float64 matmul measured in the same run\); at "
                  r"batch 4096 the adaptive sweep reaches ([\d.]+)% of it and the "
                  r"fixed-step one ([\d.]+)%",
                  text)
    assert m, "the machine-limit sentence changed: update this test"
    assert float(m[1]) == float(f"{lim['forward_sweep']['limit_sims_per_s']:.2e}")
    assert _same(m[2], doc["peak_flops"]["matmul_flops"], 1e9)
    assert _same(m[3], 100 * lim["forward_sweep"]["fraction"])
    assert _same(m[4], 100 * lim["forward_sweep_fixed"]["fraction"])
    acc = doc["accuracy"]
    m = re.search(r"`SolverOptions\(fixed_dt=0\.05\)` is within ([\d.e-]+) \(relative, worst "
                  r"metric\) of an adaptive solve at rtol = atol = 1e-9, 0\.1 s within "
                  r"([\d.e-]+)", text)
    assert m and float(m[1]) == float(f"{acc['fixed_0.05']['max_rel']:.1e}")
    assert float(m[2]) == float(f"{acc['fixed_0.1']['max_rel']:.1e}")


def test_scalar_state_figures_match_their_artefacts():
    one_doc = _artefact("bench_scalar_state.json")
    one = one_doc["rows"]
    two = _artefact("bench_scalar_state_2_devices.json")["rows"]
    text = _flat("## Sweeps at scale")
    m = re.search(r"on one CPU device `vmap\(simulate\)` ([\d,]+) sims/s, "
                  r"`vmap\(diffeqsolve\)` with the state a tuple of scalars ([\d,]+) "
                  r"\(([\d.]+)×\) and the sweep ([\d,]+) \(([\d.]+)×\); with the host split "
                  r"into 2 devices \(the vmaps' batch sharded\) ([\d,]+), ([\d,]+) and "
                  r"([\d,]+) \(([\d.]+)×\)", text)
    assert m, "the scalar-state sentence changed: update this test"
    a, sc, r1, sw, r2, a2, sc2, sw2, r3 = m.groups()
    assert _same_int(a, one["vmap_array"]["sims_per_s"])
    assert _same_int(sc, one["vmap_scalar"]["sims_per_s"])
    assert _same(r1, one["vmap_scalar"]["sims_per_s"] / one["vmap_array"]["sims_per_s"])
    assert _same_int(sw, one["sweep"]["sims_per_s"])
    assert _same(r2, one["sweep"]["sims_per_s"] / one["vmap_array"]["sims_per_s"])
    assert _same_int(a2, two["vmap_array"]["sims_per_s"])
    assert _same_int(sc2, two["vmap_scalar"]["sims_per_s"])
    assert _same_int(sw2, two["sweep"]["sims_per_s"])
    assert _same(r3, two["sweep"]["sims_per_s"] / two["vmap_array"]["sims_per_s"])
    m = re.search(r"Plain `vmap\(simulate\)` left on one device of that host does "
                  r"better than sharded, ([\d,]+) sims/s, and the sweep is ([\d.]+)× "
                  r"that \(median of the rounds ([\d.]+)×\)", text)
    assert m, "the unsharded-vmap sentence changed: update this test"
    one_dev = _artefact("bench_scalar_state_2_devices.json")
    assert _same_int(m.group(1), two["vmap_array_one_device"]["sims_per_s"])
    assert _same(m.group(2), one_dev["ratios"]["sweep_over_vmap_array_one_device"])
    assert _same(m.group(3),
                 one_dev["median_ratio_per_round"]["sweep_over_vmap_array_one_device"])
    m = re.search(r"runs the same 1024 stops three ways, interleaved over (\w+) rounds",
                  text)
    assert m, "the rounds sentence changed: update this test"
    per_round = one_doc["ratios_per_round"]
    assert per_round and all(len(r) == _WORDS.get(m[1]) for r in per_round.values())
    m = re.search(r"Per core the engine gains about ([\d.]+)×", text)
    assert m, "the per-core sentence changed: update this test"
    assert _same(m[1], one_doc["ratios"]["sweep_over_vmap_array"])


def test_before_and_after_sweep_ratios_match_their_artefact():
    doc = _artefact("bench_sweep_vs_vmap.json")
    text = _flat("## Sweeps at scale")
    m = re.search(r"before \((\w+)\) the sweep's best run time gave ([\d.]+)× "
                  r"`vmap\(simulate\)` and its wall-clock ([\d.]+)×, after ([\d.]+)× "
                  r"and ([\d.]+)×", text)
    assert m, "the before/after sentence changed: update this test"
    before, after = doc["trees"]
    assert before["commit"].startswith(m[1])
    assert _same(m[2], before["ratio_best_run_time"])
    assert _same(m[3], before["ratio_best_wall"])
    assert _same(m[4], after["ratio_best_run_time"])
    assert _same(m[5], after["ratio_best_wall"])
    doc = _artefact("bench_sweep_vs_vmap_2026-12-25.json")
    m = re.search(r"ran it again, at (\w+) and (\w+) "
                  r"\(`bench_sweep_vs_vmap_2026-12-25\.json`\): the sweep's best run time "
                  r"gave ([\d.]+)× and ([\d.]+)× `vmap\(simulate\)`, its wall-clock "
                  r"([\d.]+)× and ([\d.]+)×, the medians of the calls ([\d.]+)× and "
                  r"([\d.]+)× \(run time\)", text)
    assert m, "the 2026-12-25 before/after sentence changed: update this test"
    before, after = doc["trees"]
    assert before["commit"].startswith(m[1]) and after["commit"].startswith(m[2])
    for printed, value in zip(m.groups()[2:], (
            before["ratio_best_run_time"], after["ratio_best_run_time"],
            before["ratio_best_wall"], after["ratio_best_wall"],
            before["ratio_median_run_time"], after["ratio_median_run_time"]),
            strict=True):
        assert _same(printed, value), printed


_PERF_ROW = r"^\| {} \| ([\d.]+) ms(?: \(compile ([\d.]+) s\))? \| ([\d.]+) ms \(([\d.]+)×\) \| ([\d.]+) ms \(([\d.]+)×\) \| ([\d.]+) ms \(([\d.]+)×\) \|"


def test_single_run_table_matches_its_artefact():
    doc = _artefact("bench_simulate.json")
    d, sc, ca, r = doc["difffun"], doc["scipy"], doc["casadi"], doc["ratios"]
    sec = _section("## Performance")
    for label, kind in (("forward, cycloidal capstan law, 24 s, all signals", "forward"),
                        ("planner, 0.25 m/s² on car 1", "planner")):
        m = re.search(_PERF_ROW.format(re.escape(label)), sec, flags=re.M)
        assert m, label
        ms, comp, rk, rkr, dop, dopr, cas, casr = m.groups()
        assert _same(ms, d[kind]["time_per_run_s"], 1e-3)
        if comp:
            assert _same(comp, d[kind]["compile_s"])
        assert _same(rk, sc[f"{kind}_RK45"]["time_per_run_s"], 1e-3)
        assert _same(rkr, r[f"{kind}_vs_scipy_RK45"])
        assert _same(dop, sc[f"{kind}_DOP853"]["time_per_run_s"], 1e-3)
        assert _same(dopr, r[f"{kind}_vs_scipy_DOP853"])
        assert _same(cas, ca[f"{kind}_single"]["time_per_run_s"], 1e-3)
        assert _same(casr, r[f"{kind}_vs_casadi_single"])
    g = d["gradient"]
    m = re.search(r"\| ([\d.]+) ms forward-mode \(([\d.]+)× the final-state forward "
                  r"run timed in the same rounds\); ([\d.]+) ms reverse \(([\d.]+)×\)",
                  sec)
    assert m and _same(m[1], g["forward_mode_jacfwd"]["time_s"], 1e-3)
    assert _same(m[2], g["forward_mode_jacfwd"]["ratio_to_forward"])
    assert _same(m[3], g["reverse_default"]["time_s"], 1e-3)
    assert _same(m[4], g["reverse_default"]["ratio_to_forward"])
    m = re.search(r"one device\) \| ([\d,]+) sims/s \| (\d+)× its loop \| \| ([\d.]+)× its "
                  r"`map`", sec)
    assert m and _same_int(m[1], d["batch"]["1024"]["sims_per_s"])
    assert _same_int(m[2], r["batch_1024_vs_scipy_RK45_loop"])
    assert _same(m[3], r["batch_1024_vs_casadi_map"])


def test_issue_14_single_run_and_gradient_bullets_match_their_artefact():
    doc = _artefact("bench_simulate.json")
    assert doc["provenance"]["xla_setup"]["status"] == "applied"
    d, ca, r = doc["difffun"], doc["casadi"], doc["ratios"]
    text = " ".join(_section("## Performance").split())
    g = d["gradient"]["forward_mode_jacfwd"]
    sc = d["forward_mode_scaling"]
    ratio = g["ratio_to_forward"]
    verdict = "met in this run" if ratio <= 4 else "not met"
    m = re.search(
        r"Gradient ≤ 4× a forward run: " + verdict + r", ([\d.]+)×.*?\*\* .*? "
        r"final-state forward run, ([\d.]+) ms, timed in interleaved rounds\)\. Its "
        r"compile, ([\d.]+) s, is ([\d.]+)× the final-state run's \(goal ≤ 3×: met; "
        r"reverse "
        r"([\d.]+) s\)\. .*? costs ([\d.]+)× \(k = 1\), ([\d.]+)× \(2\), "
        r"([\d.]+)× \(3\), ([\d.]+)× \(4\), ([\d.]+)× \(8\) and ([\d.]+)× "
        r"\((\d+), as vmapped JVPs\) a forward run: a fixed ([\d.]+) forward runs and "
        r"([\d.]+) per direction", text)
    assert m, "the gradient bullet changed: update this test"
    assert _same(m[1], ratio)
    assert _same(m[2], d["gradient_forward_final_state_s"], 1e-3)
    assert _same(m[3], g["compile_s"])
    compile_ratio = g["compile_s"] / d["forward_final_state"]["compile_s"]
    assert compile_ratio <= 3 and _same(m[4], compile_ratio)
    assert _same(m[5], d["gradient"]["reverse_default"]["compile_s"])
    ks = ("1", "2", "3", "4", "8", m[12])
    for printed, k in zip(m.groups()[5:11], ks, strict=True):
        assert _same(printed, sc["directions"][k]["ratio_to_forward"]), k
    assert int(m[12]) == d["gradient_parameters"]
    assert _same(m[13], sc["fixed_forward_runs"])
    assert _same(m[14], sc["per_direction_forward_runs"])
    # With XLA's default (the run before, same commit): the step between two
    # numbers of directions, where the loop's largest array crosses 512 bytes
    old = _artefact("bench_simulate_xla_default.json")
    assert old["provenance"]["xla_setup"]["status"] == "opted_out"
    assert old["provenance"]["commit"] == doc["provenance"]["commit"]
    osc = old["difffun"]["forward_mode_scaling"]["directions"]
    m = re.search(r"With XLA's default the same series rose from ([\d.]+)× to "
                  r"([\d.]+)× between (\d+) and (\d+) directions, where the step "
                  r"loop's largest array grows from (\d+) to (\d+) bytes", text)
    assert m, "the default-XLA step sentence changed: update this test"
    lo, hi = m[3], m[4]
    steps = [osc[k]["ratio_to_forward"] for k in ks]
    jump = int(np.argmax(np.diff(steps)))
    assert (ks[jump], ks[jump + 1]) == (lo, hi), steps  # the largest rise
    assert _same(m[1], osc[lo]["ratio_to_forward"])
    assert _same(m[2], osc[hi]["ratio_to_forward"])
    assert int(m[5]) == osc[lo]["loop_body_largest_array_bytes"] <= 512
    assert int(m[6]) == osc[hi]["loop_body_largest_array_bytes"] > 512
    m = re.search(
        r"A single run ≥ 2× CasADi's CVODES: forward (met|not met), ([\d.]+)×; "
        r"planner (met|not met), ([\d.]+)×\*\* \(compile ≤ 3 s: (met|not met in this "
        r"run), ([\d.]+) s\)\. CVODES \(BDF\) "
        r"takes (\d+) steps and (\d+) right-hand-side evaluations for the "
        r"forward run, Tsit5 (\d+) steps of 6 evaluations each\. A difffun "
        r"step costs ([\d.]+)× a CVODES step \(planner ([\d.]+)×\), so an "
        r"evaluation costs ([\d.]+) of CVODES's, and the Runge–Kutta "
        r"method needs ([\d.]+)× as many of them\. Saving 2,401 samples now costs "
        r"little: the final-state run took ([\d.]+) ms", text)
    assert m, "the single-run bullet changed: update this test"
    fwd, plan = r["forward_vs_casadi_single"], r["planner_vs_casadi_single"]
    assert m[1] == ("met" if fwd >= 2 else "not met") and _same(m[2], fwd)
    assert m[3] == ("met" if plan >= 2 else "not met") and _same(m[4], plan)
    compile_max = max(d[k]["compile_s"] for k in ("forward", "planner"))
    assert m[5] == ("met" if compile_max <= 3 else "not met in this run")
    assert _same(m[6], compile_max)
    fc = ca["forward_single"]
    assert int(m[7]) == fc["solver_steps"] and int(m[8]) == fc["rhs_evaluations"]
    assert int(m[9]) == d["forward"]["solver_steps"]
    assert _same(m[10], r["forward_time_per_step_vs_casadi"])
    assert _same(m[11], r["planner_time_per_step_vs_casadi"])
    evals = 6 * d["forward"]["solver_steps"]
    per_eval = (d["forward"]["time_per_run_s"] / evals) / (
        fc["time_per_run_s"] / fc["rhs_evaluations"])
    assert _same(m[12], per_eval)
    assert _same(m[13], evals / fc["rhs_evaluations"])
    assert _same(m[14], d["forward_final_state"]["time_per_run_s"], 1e-3)


def test_xla_default_before_and_after_match_their_artefacts():
    new, old = (_artefact(f) for f in ("bench_simulate.json",
                                       "bench_simulate_xla_default.json"))
    assert old["provenance"]["date"] < new["provenance"]["date"]
    text = " ".join(_section("## Performance").split())
    m = re.search(
        r"the forward run took ([\d.]+) ms against CasADi's ([\d.]+) ms \(([\d.]+)×\), "
        r"the planner ([\d.]+) ms against ([\d.]+) ms \(([\d.]+)×\), and the "
        r"gradient cost ([\d.]+)× a forward run \(forward mode; reverse ([\d.]+)×\)\. "
        r"With it, in the next run: forward ([\d.]+)×, planner ([\d.]+)×, gradient "
        r"([\d.]+)×", text)
    assert m, "the before/after sentence changed: update this test"
    fwd_ms, cas_ms, fwd_x, plan_ms, cas_plan_ms, plan_x, grad_x, rev_x = m.groups()[:8]
    d, c, r = old["difffun"], old["casadi"], old["ratios"]
    assert _same(fwd_ms, d["forward"]["time_per_run_s"], 1e-3)
    assert _same(cas_ms, c["forward_single"]["time_per_run_s"], 1e-3)
    assert _same(fwd_x, r["forward_vs_casadi_single"])
    assert _same(plan_ms, d["planner"]["time_per_run_s"], 1e-3)
    assert _same(cas_plan_ms, c["planner_single"]["time_per_run_s"], 1e-3)
    assert _same(plan_x, r["planner_vs_casadi_single"])
    assert _same(grad_x, d["gradient"]["forward_mode_jacfwd"]["ratio_to_forward"])
    assert _same(rev_x, d["gradient"]["reverse_default"]["ratio_to_forward"])
    r = new["ratios"]
    assert _same(m[9], r["forward_vs_casadi_single"])
    assert _same(m[10], r["planner_vs_casadi_single"])
    assert _same(m[11], new["difffun"]["gradient"]["forward_mode_jacfwd"][
        "ratio_to_forward"])
    # the threshold the README names is the one the run had
    m = re.search(r"`xla_cpu_small_while_loop_byte_threshold`, raised from 1 kB to "
                  r"(\d+) kB", text)
    assert m and int(m[1]) * 1000 == new["provenance"]["xla_setup"]["small_loop_bytes"]


def test_cli_times_match_their_artefact():
    jobs = _artefact("bench_cli.json")["jobs"]
    text = _flat("## Performance")
    m = re.search(r"`difffun reproduce` ([\d.]+) s; `difffun identify` on the "
                  r"identification test bed ([\d.]+) s \(goal ≤ 20 s\); `difffun sweep` 64 × "
                  r"16 with the heatmap ([\d.]+) s \(goal ≤ 60 s\); `difffun drive "
                  r"--controller energy` ([\d.]+) s; `import difffun` alone ([\d.]+) s", text)
    assert m, "the CLI timing sentence changed: update this test"
    for got, job in zip(m.groups(), ("reproduce", "identify", "sweep", "drive",
                                     "import difffun"), strict=True):
        assert _same(got, jobs[job]["wall_s"]), job
    rows = re.findall(r"^\| (\w+) \| ([\d.]+) s \| ([\d.]+) s \|$",
                      _section("## Performance"), flags=re.M)
    assert [r[0] for r in rows] == ["simulate", "simulate_A", "reproduce", "identify",
                                    "sweep", "drive", "tune", "crane", "export"]
    for job, cold, warm in rows:
        assert _same(cold, jobs[job]["cache_cold"]["wall_s"]), job
        assert _same(warm, jobs[job]["cache_warm"]["wall_s"]), job
    m = re.search(r"Measured here \(([\d-]+), with the XLA option above; 2 cores, "
                  r"load average ([\d.]+)–([\d.]+), wall time, cache off\)", text)
    assert m, "the CLI load-average sentence changed: update this test"
    prov = _artefact("bench_cli.json")["provenance"]
    assert m[1] == prov["date"][:10] and prov["xla_setup"]["status"] == "applied"
    low, high = m[2], m[3]

    def loads(node):
        if isinstance(node, dict):
            for key, value in node.items():
                if key == "load_average_at_start":
                    yield value
                else:
                    yield from loads(value)
        elif isinstance(node, list):
            for value in node:
                yield from loads(value)

    every = list(loads(jobs))
    assert every, "bench_cli.json records no load average"
    assert _same(low, min(every)) and _same(high, max(every))
    m = re.search(r"A warm `simulate` is the import \(([\d.]+) s\) plus", text)
    assert m, "the warm-simulate sentence changed: update this test"
    assert _same(m[1], jobs["import difffun"]["wall_s"])
    m = re.search(r"warm goals \(simulate ≤ 4 s, identify ≤ 6 s\), simulate's is "
                  r"(met|not met) in this run \(([\d.]+) s\) and identify's "
                  r"(is|is not) \(([\d.]+) s\)", text)
    assert m, "the warm-goals sentence changed: update this test"
    sim, ident = (jobs[k]["cache_warm"]["wall_s"] for k in ("simulate", "identify"))
    assert _same(m[2], sim) and _same(m[4], ident)
    assert m[1] == ("met" if sim <= 4 else "not met")
    assert m[3] == ("is" if ident <= 6 else "is not")


def test_friction_model_table_matches_its_artefact():
    doc = _artefact("friction_study.json")["table"]
    laws = {"case A (its 3 loads)": "A", "case B": "B", "case C": "C",
            "one law, all nine": "one_law", "shortest stop, all nine": "shortest_stop"}
    models = {"tanh, v_ε = 0.005": "tanh_0.005", "tanh, v_ε = 0.01 (tuned for)":
              "tanh_0.01", "tanh, v_ε = 0.02": "tanh_0.02", "stick–slip": "stick_slip"}
    rows = re.findall(
        r"^\| ([^|]+?) \| ([^|]+?) \| ([\d.]+) m/s² \| ([\d.]+) m/s³ \| ([\d.]+) m \| "
        r"([\d.]+) mm \| ([^|]+?) \|$",
        _section("## Tuning deceleration laws"), flags=re.M,
    )
    assert len(rows) == 20, rows
    for law, model, peak, jerk, stop, residual, step in rows:
        r = doc[laws[law]][models[model]]
        assert _same(peak, r["peak_acceleration"]), (law, model, peak)
        assert _same(jerk, r["peak_jerk"]), (law, model, jerk)
        assert _same(stop, r["stop_distance"]), (law, model, stop)
        assert _same(residual, r["residual_amplitude"], 1e-3), (law, model, residual)
        if model == "stick–slip":
            m = re.match(r"([\d.]+) m/s² \((\d+) transitions\)", step)
            assert m and _same(m[1], r["largest_acceleration_step"]), (law, step)
            assert int(m[2]) == r["most_transitions"]
        else:
            assert step == "–"
    text = " ".join(_section("## Tuning deceleration laws").split())
    m = re.search(r"friction_study\.py`, (\d+) s;", text)
    assert m and _same(m[1], _artefact("friction_study.json")["wall_time_s"])
    cost = _artefact("friction_study.json")["cost"]
    m = re.search(r"forward run compiles in ([\d.]+) s instead of ([\d.]+) s and runs in "
                  r"([\d.]+) ms instead of ([\d.]+) ms.*?compiles in ([\d.]+) s instead of "
                  r"([\d.]+) s and runs in ([\d.]+) ms instead of ([\d.]+) ms", text)
    assert m, "the cost sentence changed: update this test"
    ss, th = cost["stick_slip"], cost["tanh"]
    want = [(ss["forward_compile_s"], 1), (th["forward_compile_s"], 1),
            (ss["forward_run_s"], 1e-3), (th["forward_run_s"], 1e-3),
            (ss["jacfwd_compile_s"], 1), (th["jacfwd_compile_s"], 1),
            (ss["jacfwd_run_s"], 1e-3), (th["jacfwd_run_s"], 1e-3)]
    for got, (value, scale) in zip(m.groups(), want, strict=True):
        assert _same(got, value, scale), (got, value)
    m = re.search(r"\(the one law reaches ([\d.]+) m/s²\)", text)
    assert m and _same(m[1], doc["one_law"]["tanh_0.005"]["peak_acceleration"])
    m = re.search(r"regular jerk ([\d.]+) / ([\d.]+) / ([\d.]+) m/s³", text)
    for got, key in zip(m.groups(), ("tanh_0.005", "tanh_0.01", "tanh_0.02"), strict=True):
        assert _same(got, doc["one_law"][key]["peak_jerk"])
    m = re.search(r"with v_ε = 0\.02, for case A \(([\d.]+) m/s²\) and the one law "
                  r"\(([\d.]+) m/s²\): .*? case A: ([\d.]+) / ([\d.]+) / ([\d.]+) "
                  r"m/s³\)",
                  text)
    assert m, "the v_ε = 0.02 sentence changed: update this test"
    assert _same(m[1], doc["A"]["tanh_0.02"]["peak_acceleration"])
    assert _same(m[2], doc["one_law"]["tanh_0.02"]["peak_acceleration"])
    for got, key in zip(m.groups()[2:], ("tanh_0.005", "tanh_0.01", "tanh_0.02"),
                        strict=True):
        assert _same(got, doc["A"][key]["peak_jerk"])
    # the peaks that "do not depend on the friction model": the others, every model
    for law, r in doc.items():
        moved = {k for k in r if f"{r[k]['peak_acceleration']:.3f}"
                 != f"{r['tanh_0.01']['peak_acceleration']:.3f}"}
        allowed = {"one_law": {"tanh_0.005", "tanh_0.02"}, "A": {"tanh_0.02"}}
        assert moved <= allowed.get(law, set()), (law, moved)
    m = re.search(r"residual oscillation ([\d.]+) mm for case B and the shortest "
                  r"stop\), .*? at most ([\d.]+) m/s² \(a reversal", text)
    assert m, "the stick–slip residual sentence changed: update this test"
    for law in ("B", "shortest_stop"):
        ss = doc[law]["stick_slip"]
        assert _same(m[1], ss["residual_amplitude"], 1e-3), law
    assert _same(m[2], max(r["stick_slip"]["largest_acceleration_step"]
                           for r in doc.values()))
    m = re.search(r"The largest move of a stop is ([\d.]+) mm \(case B and the one "
                  r"law stop at ([\d.]+) m under stick–slip: ([\d.]+) mm beyond "
                  r"the 18 m they were tuned for under tanh\); the shortest stop's "
                  r"worst jerk stays ([\d.]+) m/s³ \(it is at the start", text)
    assert m, "the stop-shift sentence changed: update this test"
    # the move: stick–slip against the v_ε = 0.01 the laws were tuned for
    assert _same(m[1], max(abs(r["stick_slip"]["stop_distance"]
                               - r["tanh_0.01"]["stop_distance"])
                           for r in doc.values()), 1e-3)
    for law in ("B", "one_law"):
        stop = doc[law]["stick_slip"]["stop_distance"]
        assert _same(m[2], stop) and _same(m[3], stop - 18.0, 1e-3), law
    ss = doc["shortest_stop"]
    assert _same(m[4], ss["tanh_0.01"]["peak_jerk"])
    assert _same(m[4], ss["stick_slip"]["peak_jerk"])


#: The README's groups of peaks in the accuracy table of the peaks along the steps.
_PEAK_GROUPS = {
    "car accelerations": ("car1_peak_acceleration", "car2_peak_acceleration"),
    "car jerks": ("car1_peak_jerk", "car2_peak_jerk"),
    "wire tensions (min and max)": ("wire1_min_tension", "wire2_min_tension",
                                    "wire1_max_tension", "wire2_max_tension"),
    "motor torque": ("motor_peak_torque",),
    "residual amplitudes": ("car1_residual_amplitude", "car2_residual_amplitude"),
}


def test_peaks_along_the_steps_figures_match_their_artefact():
    """Issue 14.1's table: the engine now and before in one run of two rounds
    (bench_batch.py --metrics-only), the cost and profile sentences, the step before
    it (jerks only refined, against every peak refined), the accuracy table and the
    figures at the workload tolerance."""
    def pair(stem):  # (second round, first round)
        return (_artefact(f"bench_batch_metrics{stem}.json"),
                _artefact(f"bench_batch_metrics{stem}_round1.json"))
    (now, now1), (before, before1) = pair(""), pair("_before")
    (hist, hist1), (hist0, hist01) = pair("_jerks_only"), pair("_every_peak_refined")
    for docs, commit in (((now, now1), "aabf9b1"), ((before, before1), "84a5378"),
                         ((hist, hist1), "8a3acbb"), ((hist0, hist01), "a022d08")):
        for doc in docs:
            assert doc["provenance"]["commit"].startswith(commit), commit
    assert (before1["provenance"]["date"] < now1["provenance"]["date"]
            < before["provenance"]["date"] < now["provenance"]["date"])
    assert hist1["provenance"]["date"] < hist0["provenance"]["date"] < hist[
        "provenance"]["date"]
    text = _section("## Sweeps at scale")
    flat = " ".join(text.split())
    rows, old = now["metrics_cost"]["rows"], before["metrics_cost"]["rows"]
    found = re.findall(r"^\| ([a-z0-9 ,()/]+?) \| ([\d,]+) \| ([\d.]+) \| ([\d,]+) "
                       r"\| ([\d.]+) \|$", text, flags=re.M)
    labels = {
        "stop distances only": "stop_distances",
        "one peak (car 2 acceleration)": "one_peak",
        "all 13, peaks along the steps (default)": "all_13_steps",
        "all 13, sampled every 10 ms": "all_13_sampled_10ms",
    }
    assert [f[0] for f in found] == list(labels), found
    for label, rate, ratio, rate0, ratio0 in found:
        for row, r, x in ((rows, rate, ratio), (old, rate0, ratio0)):
            assert _same_int(r, row[labels[label]]["sims_per_s"]), label
            assert _same(x, row[labels[label]]["ratio_to_stop_distances"]), label

    def all13(doc):
        return doc["metrics_cost"]["rows"]["all_13_steps"]["ratio_to_stop_distances"]
    m = re.search(r"The first round measured ([\d.]+)× against ([\d.]+)× for all 13",
                  flat)
    assert m, "the first-round sentence changed: update this test"
    assert _same(m[1], all13(now1)) and _same(m[2], all13(before1))
    m = re.search(r"Issue 14's goal, at least 50% of the stop-distance-only rate, is "
                  r"met in both rounds, with little to spare: (\d+)% and (\d+)%\. "
                  r"Between processes the same program's ratio moves by several "
                  r"hundredths \(the before runs: ([\d.]+)× and ([\d.]+)×\)", flat)
    assert m, "the goal sentence changed: update this test"
    assert _same(m[1], 100 * all13(now)) and _same(m[2], 100 * all13(now1))
    assert _same(m[3], all13(before1)) and _same(m[4], all13(before))
    for doc in (now, now1):
        assert all13(doc) >= 0.5
        assert doc["targets_met"]["all_13_metrics_ge_50pct_of_stop_distances"]

    def cost(row):
        return 1 / row["ratio_to_stop_distances"] - 1
    m = re.search(r"Adding every comfort metric now costs ([\d.]+)× the integration's "
                  r"time instead of ([\d.]+)× \((\d+)× sampled every 10 ms\)", flat)
    assert m, "the cost sentence changed: update this test"
    assert _same(m[1], cost(rows["all_13_steps"]))
    assert _same(m[2], cost(old["all_13_steps"]))
    assert _same(m[3], cost(rows["all_13_sampled_10ms"]))
    m = re.search(r"compiles in about the same time \(([\d.]+) s against ([\d.]+) s "
                  r"before; first round ([\d.]+) s against ([\d.]+) s\)", flat)
    assert m, "the compile sentence changed: update this test"
    for printed, doc in zip(m.groups(), (now, before, now1, before1), strict=True):
        assert _same(printed, doc["metrics_cost"]["rows"]["all_13_steps"]["compile_s"])
    prof = _artefact("profile_batch_peaks.json")
    assert prof["provenance"]["commit"].startswith("aabf9b1")
    assert _artefact("profile_batch_peaks_jerks_only.json")["provenance"][
        "commit"].startswith("f9bf3d1")
    v = prof["variants"]
    m = re.search(r"all 13 run at ([\d.]+)×; without the interior estimates \(the "
                  r"step ends only\) at ([\d.]+)×, without the rates at the step ends "
                  r"\(the JVP\) at ([\d.]+)×, without the jerks' refinement at "
                  r"([\d.]+)×", flat)
    assert m, "the profile sentence changed: update this test"
    for printed, key in zip(m.groups(), ("all13", "all13_end_estimates",
                                         "all13_no_rates", "all13_no_refinement"),
                            strict=True):
        assert _same(printed, v[key]["ratio_to_stop"]), key
    m = re.search(r"took all 13 from ([\d.]+)× to ([\d.]+)× the stop-distance-only "
                  r"rate \(first round ([\d.]+)× to ([\d.]+)×\)", flat)
    assert m, "the step-before sentence changed: update this test"
    for printed, doc in zip(m.groups(), (hist0, hist, hist01, hist1), strict=True):
        assert _same(printed, all13(doc))
    acc, acc0 = hist["metrics_accuracy"], hist0["metrics_accuracy"]
    m = re.search(r"it moved the car accelerations' figure from ([\d.e−-]+) to "
                  r"([\d.e−-]+) and the capstan stop's least margin over 10 ms "
                  r"sampling "
                  r"\(([\d.]+)× → ([\d.]+)×\), and no other", flat)
    assert m, "the what-moved sentence changed: update this test"

    def table(a):  # the accuracy table's figures at rtol 1e-10, as printed
        out = {}
        for label, names in _PEAK_GROUPS.items():
            for key in ("steps", "sampled_10ms"):
                worst = max(a[k]["estimator_rtol_1e-10"][key][n]
                            for k in a for n in names)
                out[label, key] = f"{worst:.1e}"
        return out
    t, t0 = table(acc), table(acc0)
    moved = {k for k in t if t[k] != t0[k]}
    assert moved == {("car accelerations", "steps")}, moved
    assert (m[1], m[2]) == (t0["car accelerations", "steps"],
                            t["car accelerations", "steps"])
    assert _same(m[3], acc0["forward"]["worst_ratio_10ms_over_steps"])
    assert _same(m[4], acc["forward"]["worst_ratio_10ms_over_steps"])
    assert acc0["planner"]["worst_ratio_10ms_over_steps"] == pytest.approx(
        acc["planner"]["worst_ratio_10ms_over_steps"], rel=0.05)
    # "no figure of the accuracy table below moved" today, nor the figures at 1e-6
    # that the step before's paragraph prints (compared as printed).
    assert "no figure of the accuracy table below moved" in flat
    now_acc = now["metrics_accuracy"]
    assert table(now_acc) == t == table(before["metrics_accuracy"])
    for kind in acc:
        for key in ("steps", "sampled_10ms_fast_engine"):
            for n, x in acc[kind]["total_rtol_1e-6"][key].items():
                y = now_acc[kind]["total_rtol_1e-6"][key][n]
                if not n.endswith("_stop_distance"):
                    assert f"{x:.1e}" == f"{y:.1e}", (kind, key, n)
    tot, tot0 = (a["planner"]["total_rtol_1e-6"] for a in (acc, acc0))
    ctot, ctot0 = (a["forward"]["total_rtol_1e-6"] for a in (acc, acc0))
    m = re.search(r"the planner's wire-2 minimum tension ([\d.e−-]+) off \(([\d.e−-]+) "
                  r"refined; ([\d.e−-]+) sampled every 10 ms\), the capstan stop's "
                  r"car-2 "
                  r"acceleration ([\d.e−-]+) \(([\d.e−-]+) refined; ([\d.e−-]+) "
                  r"sampled", flat)
    assert m, "the 1e-6 sentence changed: update this test"
    for printed, value in zip(m.groups(), (
            tot["steps"]["wire2_min_tension"], tot0["steps"]["wire2_min_tension"],
            tot["sampled_10ms_fast_engine"]["wire2_min_tension"],
            ctot["steps"]["car2_peak_acceleration"],
            ctot0["steps"]["car2_peak_acceleration"],
            ctot["sampled_10ms_fast_engine"]["car2_peak_acceleration"]), strict=True):
        assert float(printed) == float(f"{value:.1e}"), printed
    m = re.search(r"the planner's car-2 acceleration ([\d.e−-]+) \(([\d.e−-]+) "
                  r"refined; ([\d.e−-]+) sampled\)", flat)
    assert m, "the planner's acceleration at 1e-6 changed: update this test"
    for printed, value in zip(m.groups(), (
            tot["steps"]["car2_peak_acceleration"],
            tot0["steps"]["car2_peak_acceleration"],
            tot["sampled_10ms_fast_engine"]["car2_peak_acceleration"]), strict=True):
        assert float(printed) == float(f"{value:.1e}"), printed

    def worse(t):  # capstan-stop peaks further from 1 ms than 10 ms sampling, at 1e-6
        return [n for n, v in t["steps"].items() if not n.endswith("_stop_distance")
                and v > t["sampled_10ms_fast_engine"][n]]
    m = re.search(r"On the capstan stop (\d+) of the (\d+) peaks are further from the "
                  r"reference than the fast engine's 10 ms sampling \(.*?\); refined, "
                  r"(\d+) were\.", flat)
    assert m, "the capstan-stop comparison at 1e-6 changed: update this test"
    assert int(m[1]) == len(worse(ctot)) and int(m[3]) == len(worse(ctot0))
    assert int(m[2]) == sum(not n.endswith("_stop_distance") for n in ctot["steps"])
    m = re.search(r"that margin moved because the capstan stop's car-2 residual "
                  r"amplitude went from ([\d.e−-]+) to ([\d.e−-]+)", flat)
    assert m, "the residual-amplitude sentence changed: update this test"
    res = [a["forward"]["estimator_rtol_1e-10"]["steps"]["car2_residual_amplitude"]
           for a in (acc0, acc)]
    assert (float(m[1]), float(m[2])) == tuple(float(f"{r:.1e}") for r in res)
    # 24 s: the workload's run (bench_batch.py's FORWARD cycloidal stop, 12 s law)
    m = re.search(r"89 steps a run \(([\d.]+) s on average\)", flat)
    assert m and round(rows["all_13_steps"]["steps_per_sim"]) == 89
    assert _same(m[1], 24.0 / rows["all_13_steps"]["steps_per_sim"])
    m = re.search(r"at least ([\d.]+)× closer than 10 ms sampling \(([\d.]+)× on the "
                  r"capstan stop alone\)", flat)
    assert m, "the accuracy sentence changed: update this test"
    assert _same(m[1], min(v["worst_ratio_10ms_over_steps"] for v in acc.values()))
    assert _same(m[2], acc["forward"]["worst_ratio_10ms_over_steps"])
    found = re.findall(r"^\| ([a-z ()]+?) \| ([\d.e−-]+) \| ([\d.e−-]+) \|$", text,
                       flags=re.M)
    assert [f[0] for f in found] == list(_PEAK_GROUPS), found
    for label, steps, sampled in found:
        for key, printed in (("steps", steps), ("sampled_10ms", sampled)):
            worst = max(acc[kind]["estimator_rtol_1e-10"][key][m]
                        for kind in acc for m in _PEAK_GROUPS[label])
            assert float(printed.replace("−", "-")) == float(f"{worst:.1e}"), (
                label, key)
    assert all(v["steps_at_least_as_close_as_10ms"] for v in acc.values())
    assert now["targets_met"]["peaks_along_steps_at_least_as_close_as_10ms"]
    # The earlier design's run of 2026-12-24 (bench_batch.json).
    b = _artefact("bench_batch.json")
    assert b["provenance"]["commit"].startswith("8e518be")
    m = re.search(r"`bench_batch\.json` \(8e518be, 2026-12-24\) measured ([\d,]+) "
                  r"sims/s for the stop distances and ([\d.]+)× for all 13", flat)
    assert m, "the 8e518be sentence changed: update this test"
    brows = b["metrics_cost"]["rows"]
    assert _same_int(m[1], brows["stop_distances"]["sims_per_s"])
    assert _same(m[2], brows["all_13_steps"]["ratio_to_stop_distances"])


def test_the_cli_call_of_the_study_capstan_law_matches_its_run():
    # The study's part 4 is the CLI's default run: the same law (to the last digit)
    # as bench_slp.json's end-to-end run of the CLI's defaults, at other times.
    doc = _artefact("tune_deceleration.json")
    cap, run = doc["shortest_stop_capstan"], doc["runs"]["4"]
    dft = _artefact("bench_slp.json")["end_to_end"]["defaults"]
    text = _flat("## Scenario files and the CLI")
    m = re.search(r"The tuning study's parts 3, 4 and 5 are these library calls with "
                  r"their defaults: its capstan law "
                  r"\(part 4\) stops in ([\d.]+) m, the "
                  r"law of `difffun tune --problem "
                  r"shortest-stop --one-law` to the last "
                  r"digit, in (\d+) s there against (\d+) s in the CLI's run of "
                  r"2026-12-24 \(`bench_slp\.json`\)", text)
    assert m, "the CLI sentence on the study's capstan law changed: update this test"
    assert _same(m[1], cap["tuned_worst"]["stop_distance"])
    assert cap["tuned_worst"]["stop_distance"] == pytest.approx(
        dft["stop_distance_m"], rel=1e-13)
    assert cap["tuned_worst"]["peak_jerk"] == pytest.approx(dft["peak_jerk"], rel=1e-12)
    assert _same(m[2], cap["wall_time_s"]) and _same(m[3], dft["wall_s"])
    assert dft["flags"] == ["--one-law"]
    r = dft["resolved"]
    assert (r["coefficients"], r["stop_durations"], r["polish"], r["guard"],
            r["warm_start"]) == (cap["coefficients"], run["durations"],
                                 run["iterations"], 0.003, True)
    m = re.search(r"fine B-spline \((\d+) weights over ([\d.]+) s\)",
                  _flat("## Tuning"))
    assert m and int(m[1]) == cap["coefficients"] and float(m[2]) == cap[
        "stop_duration_s"]
    # the CLI's defaults as the README gives them
    import inspect

    import difffun as df
    from difffun._cli import tune as cli_tune  # the CLI's own defaults (on purpose)

    m = re.search(r"SLP steps on samples every `--sample-interval ([\d.]+)` s and on "
                  r"the peaks between them\) with the law on the capstan \(`--on "
                  r"capstan`, the default: (\d+) coefficients, `--stop-durations "
                  r"([\d.,]+)`, `--polish (\d+)` SLP steps at each, each duration "
                  r"started from the result of the one before \(`--warm-start`\), the "
                  r"limits tightened by `--guard ([\d.]+)`\) or on car 1 through the "
                  r"planner \(`--on car1`: (\d+) coefficients, `--stop-durations "
                  r"([\d.,]+)`, `--polish (\d+)`, `--guard ([\d.]+)`, "
                  r"`--no-warm-start`\)", text)
    assert m, "the shortest-stop CLI defaults sentence changed: update this test"
    lib = inspect.signature(df.shortest_stop).parameters
    assert float(m[1]) == cli_tune._SHORTEST_ONLY["sample_interval"] == lib[
        "dt_save"].default
    # the per-place defaults, as the CLI resolves them (the library's)
    assert float(m[9]) == df.stop_settings("car1")["guard"]
    assert not df.stop_settings("car1")["warm_start"]
    for on, (n, durations, polish, guard), warm in (
            ("capstan", m.group(2, 3, 4, 5), True),
            ("car1", m.group(6, 7, 8, 9), False)):
        args = _tune_options("--problem", "shortest-stop", "--on", on)
        assert args.coefficients == int(n) and args.polish == int(polish), on
        assert args.stop_durations == [float(x) for x in durations.split(",")], on
        assert args.guard == float(guard) and args.warm_start is warm, on
        if on == "capstan":  # the tuning section says it too
            said = re.search(r"--one-law` runs the capstan law with (\d+) weights, "
                             r"shortened from T = ([\d.]+) s to ([\d.]+) s by warm "
                             r"starts, by default", _flat("## Tuning"))
            assert said and int(said[1]) == args.coefficients
            d = args.stop_durations
            assert [float(said[2]), float(said[3])] == [d[0], d[-1]]


def test_slp_step_paragraph_matches_its_artefact():
    """The SLP-step benchmark's paragraph: LP sizes, times, ratios, the optima's
    agreement and the end-to-end CLI runs, against ``bench_slp.json``."""
    doc = _artefact("bench_slp.json")
    i = README.index("`python experiments/bench_slp.py --end-to-end`")
    text = README[i:README.index("\n\n", i)]
    flat = " ".join(text.split())
    assert doc["provenance"]["date"][:10] in flat
    ss, mp = doc["problems"]["shortest-stop"], doc["problems"]["min-peak"]
    rows = [x["rows"] for x in ss["lps"]]
    found = re.search(r"([\d,]+) to ([\d,]+) rows over (\d+) weights for the "
                      r"shortest stop at T = ([\d.]+) s \(the CLI's defaults until "
                      r"then\)", flat)
    assert found and int(found[1].replace(",", "")) == min(rows)
    assert int(found[2].replace(",", "")) == max(rows)
    assert int(found[3]) == ss["lps"][0]["weights"]
    resolved = doc["end_to_end"]["full_lp"]["resolved"]
    assert resolved["coefficients"] == int(found[3])
    assert resolved["stop_durations"] == [float(found[4])]
    solved = re.search(r"at most ([\d,]+) rows solved", flat)
    largest = max(x["largest_lp_rows"] for x in ss["lps"])
    assert int(solved[1].replace(",", "")) == largest
    steps = doc["steps"]
    assert (f"the LPs of all {steps} steps; the linearisation and re-simulation of the "
            f"{steps - 1} after the first") in flat
    assert len(ss["lps"]) == doc["steps"] == len(ss["jacobian_s"])
    m, q = ss["median"], mp["median"]
    fig = re.search(r"shortest stop's LP ([\d.]+) s → ([\d.]+) s \(([\d.]+)×\), its "
                    r"step \(linearisation ([\d.]+) s, re-simulation ([\d.]+) s\) "
                    r"([\d.]+) s → ([\d.]+) s \(([\d.]+)×\)", flat)
    assert fig, flat
    keys = ("lp_full_s", "lp_generation_s", "lp_speedup", "jacobian_s",
            "resimulation_s", "step_full_s", "step_generation_s", "step_speedup")
    for got, key in zip(fig.groups(), keys, strict=True):
        assert _same(got, m[key]), (key, got, m[key])
    agree = re.search(r"optima agree to ([\d.e-]+) \(relative\), and neither violates "
                      r"a hard row", flat)
    assert f"{ss['largest_relative_value_difference']:.1e}" == agree[1]
    assert ss["largest_hard_row_violation"] == 0.0
    assert f"from a flat start, whose {doc['steps']} steps were all rejected" in flat
    assert mp["accepted_steps"] == 0
    # all rejected: one linearisation, the rest timed again by the bench
    assert len(mp["jacobian_s"]) == 3
    assert f"those {doc['steps']} steps needed one linearisation" in flat
    mfig = re.search(r"\((\d+) weights, from a flat start, .*?\): LP ([\d.]+) s → "
                     r"([\d.]+) s \(([\d.]+)×\), its step being the linearisation "
                     r"\(([\d.]+) s, timed again by the bench", flat)
    assert int(mfig[1]) == mp["lps"][0]["weights"]
    keys = ("lp_full_s", "lp_generation_s", "lp_speedup", "jacobian_s")
    for got, key in zip(mfig.groups()[1:], keys, strict=True):
        assert _same(got, q[key]), (key, got, q[key])
    e = doc["end_to_end"]
    run = re.search(r"with (\d+) weights, T = ([\d.]+) s, (\d+) steps and a ([\d.]+)% "
                    r"guard \(the defaults before constraint generation\) took (\d+) s "
                    r"with the full LP and (\d+) s with constraint generation, both at "
                    r"([\d.]+) m and (feasible|infeasible)", flat)
    assert run, flat
    full, cg = e["full_lp"], e["constraint_generation"]
    flags = ["--one-law", "--coefficients", run[1], "--stop-durations", run[2],
             "--polish", run[3], "--guard", f"{float(run[4]) / 100:g}"]
    assert full["flags"] == cg["flags"] == flags
    assert _same(run[5], full["wall_s"]) and _same(run[6], cg["wall_s"])
    assert _same(run[7], full["stop_distance_m"])
    assert _same(run[7], cg["stop_distance_m"])
    assert full["feasible"] == cg["feasible"] == (run[8] == "feasible")
    assert full["rc"] == cg["rc"] == 0
    # today's defaults: the run's figures and its 1 ms / rtol 1e-9 re-simulation
    dft = e["defaults"]
    assert dft["flags"] == ["--one-law"] and dft["rc"] == 0
    now = re.search(r"Today's defaults \((\d+) weights, (\d+) steps at each of T = "
                    r"([\d., and]+) s with warm starts, a ([\d.]+)% guard\): "
                    r"([\d.]+) m, feasible re-simulated at 1 ms / rtol 1e-9 \(([\d.]+) "
                    r"m, jerk ([\d.]+) m/s³, residual ([\d.]+) mm\), in (\d+) s "
                    r"\((\d+) s for the whole process\): (within|beyond) issue 14's 5 "
                    r"minutes, and its 13\.0 m is (reached|not reached)"
                    r"(?: \(([\d.]+) mm under)?", flat)
    assert now, flat
    args = _tune_options("--problem", "shortest-stop", "--one-law")
    durations = [float(x) for x in re.split(r", | and ", now[3])]
    assert (args.coefficients, args.polish, args.stop_durations) == (
        int(now[1]), int(now[2]), durations)
    assert args.warm_start and _same(now[4], 100 * args.guard)
    fine = dft["fine_1ms_rtol1e-9"]
    assert dft["feasible"] and dft["fine_feasible"]
    assert _same(now[5], dft["stop_distance_m"])
    assert _same(now[6], fine["stop_distance"])
    assert _same(now[7], fine["peak_jerk"]) and _same(now[8], fine["residual"], 1e-3)
    assert _same(now[9], dft["wall_s"])
    assert _same(now[10], dft["process_wall_s"])
    assert now[11] == ("within" if dft["process_wall_s"] <= 300 else "beyond")
    assert now[12] == ("reached" if fine["stop_distance"] <= 13.0 else "not reached")
    if now[13] is not None:
        assert _same(now[13], 1e3 * (13.0 - fine["stop_distance"]))
    assert dft["resolved"] == {"coefficients": args.coefficients,
                               "stop_durations": args.stop_durations,
                               "polish": args.polish, "guard": args.guard,
                               "warm_start": args.warm_start, "on": "capstan"}


def test_cli_min_peak_defaults_paragraph_matches_its_artefact():
    """The tuning section's paragraph on df.lowest_peak (the CLI's min-peak default):
    the defaults it names are the CLI's, its figures are bench_slp.json's end-to-end
    runs (one law: 10 ms, its 1 ms / rtol 1e-9 re-simulation, wall times; per case),
    and its verdicts (the 0.31 m/s² goal, the 5 minutes) follow from them."""
    e = _artefact("bench_slp.json")["end_to_end"]
    one, per = e["min_peak_defaults"], e["min_peak_per_case_defaults"]
    text = _flat("## Tuning")
    m = re.search(r"runs the minimax SLP in two stages, (\d+) iterations on (\d+) "
                  r"weights and (\d+) on the result refitted by (\d+), the residual "
                  r"limit tightened by 1%\. `difffun tune --one-law` with its defaults "
                  r"\(.*?\): \*\*([\d.]+) m/s²\*\*, at 1 ms / rtol 1e-9 ([\d.]+) "
                  r"m/s² with a ([\d.]+) mm residual and a ([\d.]+) m stop "
                  r"\((feasible|infeasible)\), in (\d+) s \((\d+) s for the whole "
                  r"process\): issue 14's ≤ 0\.31 m/s² is (reached|not reached) from "
                  r"the CLI's defaults, (within|beyond) its 5 minutes\. .*? Per case "
                  r"\(`difffun tune`, the default problem\): A ([\d.]+), B ([\d.]+) "
                  r"and C ([\d.]+) m/s² at the 10 ms grid \(feasible\), against the "
                  r"car-1 laws' ([\d.]+) / ([\d.]+) / ([\d.]+), in (\d+) s for the "
                  r"three", text)
    assert m, "the lowest_peak paragraph changed: update this test"
    args = _tune_options("--one-law")
    assert args.on == "capstan" and args.problem == "min-peak"
    assert [int(m[2]), int(m[4])] == args.coefficients == one["resolved"][
        "coefficients"]
    assert [int(m[1]), int(m[3])] == args.polish == one["resolved"]["polish"]
    fine = one["fine_1ms_rtol1e-9"]
    assert one["rc"] == 0 and one["flags"] == ["--one-law"]
    assert _same(m[5], one["peak_acceleration"])
    assert _same(m[6], fine["peak_car_acceleration"])
    assert _same(m[7], fine["residual"], 1e-3) and _same(m[8], fine["stop_distance"])
    assert m[9] == ("feasible" if one["feasible"] and one["fine_feasible"]
                    else "infeasible")
    assert _same(m[10], one["wall_s"]) and _same(m[11], one["process_wall_s"])
    reached = (one["feasible"] and one["fine_feasible"]
               and max(one["peak_acceleration"], fine["peak_car_acceleration"]) <= 0.31)
    assert m[12] == ("reached" if reached else "not reached")
    assert m[13] == ("within" if one["process_wall_s"] <= 300 else "beyond")
    assert per["rc"] == 0 and per["flags"] == ["--per-case"] and per["feasible"]
    groups = per["peak_acceleration_per_group"]
    for got, case in zip((m[14], m[15], m[16]), "ABC", strict=True):
        assert _same(got, groups[case]), case
    car1 = _artefact("tune_deceleration.json")["per_case"]
    for got, case in zip((m[17], m[18], m[19]), "ABC", strict=True):
        assert _same(got, car1[case]["tuned_worst"]["peak_car_acceleration"]), case
    assert _same(m[20], per["wall_s"])
    took = re.search(r"in \d+ s for the three \(the car-1 pipeline's, `--on car1`, in "
                     r"the study: (\d+), (\d+) and (\d+) s\)", text)
    assert took, "the car-1 wall times after the per-case figures: update this test"
    for got, case in zip(took.groups(), "ABC", strict=True):
        assert _same(got, car1[case]["wall_time_s"]), case


def test_sincos_before_and_after_figures_match_their_artefacts():
    # The run before difffun's own sine and cosine, and the one-run before/after.
    before = _artefact("bench_batch_before_sincos.json")
    text = _flat("## Sweeps at scale")
    m = re.search(r"the ratio fell \(all 13: ([\d.]+)× at 27cc34f, "
                  r"`bench_batch_before_sincos\.json`; ([\d.]+)× at dcb6959, "
                  r"`bench_batch_stacked_signals\.json`\)", text)
    assert m, "the before-sincos sentence changed: update this test"
    assert before["provenance"]["commit"].startswith("27cc34f")
    rows = before["metrics_cost"]["rows"]
    assert _same(m[1], rows["all_13_steps"]["ratio_to_stop_distances"])
    stacked = _artefact("bench_batch_stacked_signals.json")["metrics_cost"]["rows"]
    assert _same(m[2], stacked["all_13_steps"]["ratio_to_stop_distances"])
    m = re.search(r"The run at 27cc34f, the same day with XLA's sine and cosine in the "
                  r"cycloidal law, measured ([\d,]+) sims/s adaptive and ([\d,]+) for "
                  r"`vmap\(simulate\)`; its peers ran slower then, SciPy's loop "
                  r"([\d.]+) and CasADi's `map` ([\d,]+) sims/s", text)
    assert m, "the before-sincos throughput sentence changed: update this test"
    fw = before["batches"]["forward"]["1024"]
    assert _same_int(m[1], fw["sweep"]["sims_per_s"])
    assert _same_int(m[2], fw["core"]["sims_per_s"])
    assert _same(m[3], before["scipy"]["forward_RK45_loop"]["sims_per_s"])
    assert _same_int(m[4], before["casadi"]["forward_map_1024_threads_2"]["sims_per_s"])
    ab = _artefact("bench_sincos_before_after.json")
    m = re.search(r"the stop-distance sweep of 1024 points ([\d,]+) → ([\d,]+) "
                  r"sims/s \(([\d.]+)×\), `vmap\(simulate\)` ([\d,]+) → ([\d,]+) "
                  r"\(([\d.]+)×\)", text)
    assert m, "the sincos before/after sentence changed: update this test"
    old, new = ab["trees"]
    assert old["commit"].startswith("b1a1a60") and new["commit"].startswith("dcb6959")
    assert _same_int(m[1], old["sweep_sims_per_s_run_time"])
    assert _same_int(m[2], new["sweep_sims_per_s_run_time"])
    sweep_ratio = new["sweep_sims_per_s_run_time"] / old["sweep_sims_per_s_run_time"]
    assert _same(m[3], sweep_ratio)
    assert _same_int(m[4], old["vmap_simulate_sims_per_s"])
    assert _same_int(m[5], new["vmap_simulate_sims_per_s"])
    vmap_ratio = new["vmap_simulate_sims_per_s"] / old["vmap_simulate_sims_per_s"]
    assert _same(m[6], vmap_ratio)
    now = _artefact("bench_batch.json")
    ns = now["elementwise_ns"]["ns_per_element"]
    m = re.search(r"one element at a time: ([\d.]+) and ([\d.]+) ns an element "
                  r"against ([\d.]+) ns for difffun's `sincos` \(both\), ([\d.]+) ns "
                  r"for `tanh`, ([\d.]+) ns for `exp` and ([\d.]+) ns for a "
                  r"multiply-add", text)
    assert m, "the elementwise sentence changed: update this test"
    for printed, key in zip(m.groups(), ("xla_sin", "xla_cos", "difffun_sincos",
                                         "xla_tanh", "xla_exp", "multiply_add"),
                            strict=True):
        assert _same(printed, ns[key]), key


def test_the_stacked_signals_run_and_the_profile_match_their_artefacts():
    """The bench_batch run before the signals were carried unstacked (dcb6959), and
    the kernel profile that says what limits issue 14.1, as the README quotes them."""
    old = _artefact("bench_batch_stacked_signals.json")
    assert old["provenance"]["commit"].startswith("dcb6959")
    text = _flat("## Sweeps at scale")
    m = re.search(r"The run at 2026-12-24 15:22 and dcb6959 measured ([\d,]+) sims/s "
                  r"for the stop distances, ([\d.]+)× for all 13 with the signals "
                  r"stacked", text)
    assert m, "the stacked-signals sentence changed: update this test"
    assert old["provenance"]["date"].startswith("2026-12-24T15:22")
    rows = old["metrics_cost"]["rows"]
    assert _same_int(m[1], rows["stop_distances"]["sims_per_s"])
    assert _same(m[2], rows["all_13_steps"]["ratio_to_stop_distances"])
    m = re.search(r"The run at dcb6959, before the signals were carried unstacked, "
                  r"measured ([\d,]+) sims/s adaptive, ([\d,]+) for the stop distances "
                  r"alone, and its peers ([\d.]+) and ([\d,]+) sims/s", text)
    assert m, "the dcb6959 throughput sentence changed: update this test"
    assert _same_int(m[1], old["batches"]["forward"]["1024"]["sweep"]["sims_per_s"])
    assert _same_int(m[2], rows["stop_distances"]["sims_per_s"])
    assert _same_int(m[3], old["scipy"]["forward_RK45_loop"]["sims_per_s"])
    assert _same_int(m[4], old["casadi"]["forward_map_1024_threads_2"]["sims_per_s"])
    prof = _artefact("profile_batch_peaks_2026-12-24.json")["variants"]
    m = re.search(r"Its kernel profile \(`profile_batch_peaks_2026-12-24\.json`\): the "
                  r"exact signals and their rates at every step end alone, without the "
                  r"estimates, the kept steps and the refinement, ran at ([\d.]+)× the "
                  r"stop-only rate; all 13 at ([\d.]+)×; the step loop's kernels took "
                  r"([\d.]+) ms a run and device against the stop-only loop's ([\d.]+) "
                  r"ms, the kernels run less often than every step \(the refinement, "
                  r"the "
                  r"set-up, a rarely taken branch\) ([\d.]+) ms against ([\d.]+) ms",
                  text)
    assert m, "the profile sentence changed: update this test"
    floor, full = prof["all13_no_refinement"], prof["all13"]
    assert _same(m[1], floor["ratio_to_stop"]) and floor["ratio_to_stop"] < 0.5
    assert _same(m[2], full["ratio_to_stop"])
    k = full["kernels"]
    assert _same(m[3], k["all13"]["in_loop_ms_per_run_and_device"])
    assert _same(m[4], k["stop"]["in_loop_ms_per_run_and_device"])
    assert _same(m[5], k["all13"]["outside_loop_ms_per_run_and_device"])
    assert _same(m[6], k["stop"]["outside_loop_ms_per_run_and_device"])


def test_xla_setup_figures_match_their_artefact():
    doc = _artefact("bench_xla_setup.json")
    assert "+dirty" not in doc["provenance"]["commit"]
    w = doc["workloads"]
    text = _flat("## Sweeps at scale")
    m = re.search(
        r"alternated processes \((\d+) rounds of each, one CPU device; artefact "
        r"`experiments/results/bench_xla_setup\.json`\) .*? The sweep engine's "
        r"1024-point programs keep theirs \((\d+) with and without the option\) and "
        r"give the same values \(their sums agree to the bit\): the option does not "
        r"touch them, and their best times moved by ([\d.]+)× \(stop distances\) and "
        r"([\d.]+)× \(all 13 metrics\), this machine's noise between processes\. The "
        r"16-point sweep loses its loops \((\d+) → (\d+), ([\d.]+)×\); "
        r"`vmap\(simulate\)` keeps some of them \((\d+) → (\d+) loops at 16 points, "
        r"([\d.]+)×; 64 points ([\d.]+)×; 1024 points (\d+) → (\d+), ([\d.]+)×\)\. "
        r"Single runs lose every loop: the forward run ([\d.]+)×, the planner "
        r"([\d.]+)×, the 18-parameter gradient ([\d.]+)× \(forward mode\) and "
        r"([\d.]+)× \(reverse\)\. The SLP's batched Jacobians over the nine paper "
        r"scenarios, .*? keep most of their loops \((\d+) → (\d+) loops run kernel "
        r"by kernel; their values agree to the bit\) and moved by ([\d.]+)× "
        r"\(min-peak on the capstan, 150 weights\), ([\d.]+)× \(on car 1, 30 "
        r"weights\) and ([\d.]+)× \(the shortest stop on the capstan, 150 weights\): "
        r"neither faster nor slower beyond the noise", text)
    assert m, "the XLA-option batch paragraph changed: update this test"
    g = m.groups()
    assert int(g[0]) == doc["rounds"]
    for name in ("sweep_stops_1024", "sweep_all_13_1024"):
        r = w[name]
        assert int(g[1]) == r["loops_left_off"] == r["loops_left_on"] > 0, name
        assert r["value_off"] == r["value_on"], name
    assert _same(g[2], w["sweep_stops_1024"]["speedup"])
    assert _same(g[3], w["sweep_all_13_1024"]["speedup"])
    r = w["sweep_stops_16"]
    assert (int(g[4]), int(g[5])) == (r["loops_left_off"], r["loops_left_on"])
    assert _same(g[6], r["speedup"])
    r = w["vmap_simulate_16"]
    assert (int(g[7]), int(g[8])) == (r["loops_left_off"], r["loops_left_on"]) != (0, 0)
    assert _same(g[9], r["speedup"])
    assert _same(g[10], w["vmap_simulate_64"]["speedup"])
    r = w["vmap_simulate_1024"]
    assert (int(g[11]), int(g[12])) == (r["loops_left_off"], r["loops_left_on"])
    assert _same(g[13], r["speedup"])
    for printed, name in zip(g[14:18], ("forward_final_state", "planner",
                                        "gradient_jacfwd_18", "gradient_grad_18"),
                             strict=True):
        assert w[name]["loops_left_on"] == 0 < w[name]["loops_left_off"], name
        assert _same(printed, w[name]["speedup"]), name
    slp = ("slp_min_peak_capstan_150", "slp_min_peak_car1_30",
           "slp_shortest_stop_capstan_150")
    # "neither faster nor slower beyond the noise": within the 1.28x that identical
    # sweep programs moved by between processes in the same run
    noise = max(w["sweep_all_13_1024"]["speedup"], 1 / w["sweep_stops_1024"]["speedup"])
    for printed, name in zip(g[20:], slp, strict=True):
        r = w[name]
        assert (int(g[18]), int(g[19])) == (r["loops_left_off"], r["loops_left_on"])
        assert 2 * r["loops_left_on"] > r["loops_left_off"], name  # "most"
        assert r["value_off"] == r["value_on"], name
        assert _same(printed, r["speedup"]), name
        assert 1 / noise <= r["speedup"] <= noise, name


def test_the_tune_guide_figures_match_their_artefacts():
    # docs/jobs/tune.md quotes the fixed-T capstan run and the warm starts' stop.
    text = " ".join((ROOT / "docs" / "jobs" / "tune.md").read_text().split())
    m = re.search(r"\(([\d.]+) m in its run of (\d{4}-\d\d-\d\d), over the 13\.0 m "
                  r"goal, which the warm starts meet with ([\d.]+) m\)", text)
    assert m, "the tune guide's fixed-T sentence changed: update this test"
    fixed = _artefact("tune_deceleration_fixed_T.json")
    new = _artefact("tune_deceleration.json")
    old_stop = fixed["shortest_stop_capstan"]["tuned_worst"]["stop_distance"]
    assert _same(m[1], old_stop) and old_stop > 13.0
    assert fixed["runs"]["4"]["date"].startswith(m[2])
    stop = new["shortest_stop_capstan"]["tuned_worst"]["stop_distance"]
    assert _same(m[3], stop) and stop <= 13.0
