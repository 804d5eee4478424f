"""The regression gate: the rule, the baseline's setup check, JUnit, and `optigeo regress --suite ci`
against the committed baseline (the CI gate itself), passing as is and failing with a broken source."""

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from experiments.cli import main
from experiments.regress.gate import compare, rate_check
from experiments.regress.suite import baseline_path, load_suite
from worlds import STUDY_WORLDS

COMMITTED = baseline_path("ci")
# A tiny suite of our own (kept in tmp_path): one partition trial for two sources, 8 s each.
TINY = {"scenes": ["glass_partition"], "trials": 1, "sources": ["sensor", "oracle"], "seed": 0, "sensor": "d435",
        "time_limit": 8.0}


def trials_of(junit: Path) -> list[ET.Element]:
    root = ET.parse(junit).getroot()
    suites = {s.get("name"): s for s in root.iter("testsuite")}
    return list(next(s for n, s in suites.items() if n.endswith(".trials")).iter("testcase"))


def test_rate_rule_fails_drops_beyond_the_wilson_tolerance():
    assert rate_check(6, 6, 6, 6) is None
    assert rate_check(2, 6, 4, 6) is None  # better is never a rate failure
    assert "beyond the tolerance" in rate_check(6, 6, 5, 6)  # 100% is above 5/6's upper bound 97%
    assert "beyond the tolerance" in rate_check(3, 6, 0, 6)
    assert rate_check(2, 6, 0, 6) is None  # 33% is inside 0/6's interval (0-39%): rule 1 catches that
    assert rate_check(10, 20, 7, 20) is None and rate_check(15, 20, 5, 20) is not None
    assert rate_check(3, 6, 0, 0) == "no trial ran to an outcome"


def test_compare_names_the_trial_the_source_and_what_changed():
    base = {"trials": [{"scene": "glass_door", "trial": 1, "seed": 1, "source": "oracle", "outcome": "success"},
                       {"scene": "glass_door", "trial": 0, "seed": 0, "source": "oracle", "outcome": "success"}]}
    rows = [dict(base["trials"][0], outcome="collision", collided_with="door_glass", collided_class="transparent"),
            dict(base["trials"][1])]
    [trial, rate] = compare(base, rows, ["oracle"])
    assert trial.message == ("glass_door trial 1 (seed 1), source oracle: outcome success -> collision "
                             "(with door_glass, transparent) (regressed)")
    assert rate.kind == "rate" and "1/2" in rate.message and "2/2" in rate.message
    assert compare(base, [dict(r) for r in base["trials"]], ["oracle"]) == []
    with pytest.raises(ValueError, match="suite changed"):
        compare(base, rows[:1], ["oracle"])


def test_ci_suite_covers_every_study_scene_and_the_three_sources():
    suite = load_suite("ci")
    assert suite.scenes == STUDY_WORLDS and suite.sources == ("sensor", "oracle", "student")
    baseline = json.loads(COMMITTED.read_text())
    assert len(baseline["trials"]) == len(suite.scenes) * suite.trials * len(suite.sources)
    assert baseline["written_by"] == "optigeo regress" and baseline["setup"]["sensor"] == "d435"
    assert not [t for t in baseline["trials"] if t["outcome"] == "error"]


@pytest.fixture
def tiny(tmp_path):
    suite = tmp_path / "regress_tiny.json"
    suite.write_text(json.dumps(TINY))
    return suite


def test_tiny_suite_baseline_then_pass_then_a_changed_outcome_fails(tiny, tmp_path, capsys):
    baseline = tmp_path / "regress_tiny_baseline.json"
    assert main(["regress", "--suite", str(tiny), "--update-baseline", "--workers", "1"]) == 0
    data = json.loads(baseline.read_text())
    assert [t["source"] for t in data["trials"]] == ["oracle", "sensor"]
    assert main(["regress", "--suite", str(tiny), "--workers", "1", "--junit", str(tmp_path / "j.xml")]) == 0
    assert "passed" in capsys.readouterr().out
    assert len(trials_of(tmp_path / "j.xml")) == 2
    flipped = {"success": "collision", "collision": "success", "timeout": "success", "gave_up": "success"}
    old = data["trials"][0]["outcome"]
    data["trials"][0]["outcome"] = flipped[old]
    baseline.write_text(json.dumps(data))
    assert main(["regress", "--suite", str(tiny), "--workers", "1", "--junit", str(tmp_path / "j.xml")]) == 1
    out = capsys.readouterr().out
    assert f"FAIL glass_partition trial 0 (seed 0), source oracle: outcome {flipped[old]}" in out
    failed = [c for c in trials_of(tmp_path / "j.xml") if c.find("failure") is not None]
    assert [c.get("name") for c in failed] == ["glass_partition.trial0.seed0"]


def test_a_baseline_of_another_setup_is_refused_before_running(tmp_path, capsys):
    data = json.loads(COMMITTED.read_text())
    data["setup"]["nav_profile"] = "some-other-profile"
    other = tmp_path / "other.json"
    other.write_text(json.dumps(data))
    assert main(["regress", "--suite", "ci", "--baseline", str(other), "--junit", str(tmp_path / "j.xml")]) == 2
    err = capsys.readouterr().err
    assert "navigation profile 'some-other-profile'" in err and "--update-baseline" in err
    data = json.loads(COMMITTED.read_text())
    data["setup"]["sensor_config"]["glass_leak_prob"] = 0.1
    other.write_text(json.dumps(data))
    assert main(["regress", "--suite", "ci", "--baseline", str(other)]) == 2
    assert "sensor_config.glass_leak_prob" in capsys.readouterr().err
    assert not (tmp_path / "j.xml").exists()


def test_bad_input_exit_2(tmp_path, capsys):
    assert main(["regress", "--suite", "nightly-none"]) == 2
    assert "expected one of ['ci']" in capsys.readouterr().err
    assert main(["regress", "--suite", "ci", "--sources", "lidar"]) == 2
    assert "not in baseline" in capsys.readouterr().err
    assert main(["regress", "--suite", "ci", "--update-baseline", "--sources", "oracle"]) == 2
    mine = tmp_path / "mine.json"
    mine.write_text("{}")
    assert main(["regress", "--suite", "ci", "--update-baseline", "--baseline", str(mine)]) == 2
    assert "not written by `optigeo regress`" in capsys.readouterr().err
    assert mine.read_text() == "{}"


def test_ci_gate_passes_against_the_committed_baseline(tmp_path, capsys):
    """The gate CI runs (`make test`): the ci suite as committed, every trial as in the baseline."""
    junit = tmp_path / "ci.xml"
    code = main(["regress", "--suite", "ci", "--junit", str(junit)])
    out = capsys.readouterr().out
    assert code == 0, out
    cases = trials_of(junit)
    suite = load_suite("ci")
    assert len(cases) == len(json.loads(COMMITTED.read_text())["trials"]) == len(suite.scenes) * suite.trials * 3
    assert not [c for c in cases if c.find("failure") is not None or c.find("error") is not None]


def test_gate_fails_when_the_oracle_is_replaced_by_the_raw_sensor(tmp_path, capsys):
    """Break a depth source on purpose: the oracle's row run by the raw sensor. The trials that must
    fail are those where the baseline's sensor and oracle outcomes differ (the sensor meets glass)."""
    baseline = json.loads(COMMITTED.read_text())["trials"]
    outcome = {(t["scene"], t["trial"], t["source"]): t for t in baseline}
    expected = sorted(f"{s}.trial{i}.seed{t['seed']}" for (s, i, src), t in outcome.items()
                      if src == "oracle" and outcome[(s, i, "sensor")]["outcome"] != t["outcome"])
    assert expected, "the ci suite needs a trial where the sensor fails and the oracle does not"
    junit = tmp_path / "broken.xml"
    code = main(["regress", "--suite", "ci", "--sources", "oracle=sensor", "--junit", str(junit)])
    out = capsys.readouterr().out
    assert code == 1, out
    assert "note: source oracle runs 'sensor' (the baseline ran 'oracle')" in out
    assert "source oracle: outcome success -> " in out and "(seed " in out and "(regressed)" in out
    assert "FAILED" in out.splitlines()[-1]
    cases = trials_of(junit)
    assert len(cases) == len(STUDY_WORLDS) * load_suite("ci").trials
    assert {c.get("classname") for c in cases} == {"regress.ci.oracle"}
    assert sorted(c.get("name") for c in cases if c.find("failure") is not None) == expected
