"""JUnit XML of a regression run: one test case per trial, one per source's rate check.

Layout (the schema Jenkins, GitLab and GitHub reporters read):

    <testsuites name="optigeo regress ci" tests= failures= errors=>
      <testsuite name="regress.ci.trials">   one <testcase> per trial:
          classname regress.ci.<source>, name <scene>.trial<i>.seed<s>, time = wall seconds;
          <failure> when its outcome changed, <error> when it errored
      <testsuite name="regress.ci.rates">    one <testcase> per source (rule 2 of gate.py)
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from experiments.regress.gate import Finding, describe, trial_key

ROOT_PREFIX = "optigeo regress "  # how a JUnit file written here is recognised (--junit overwrite check)


def _suite(parent: ET.Element, name: str, cases: list[ET.Element]) -> None:
    failures = sum(c.find("failure") is not None for c in cases)
    errors = sum(c.find("error") is not None for c in cases)
    time = sum(float(c.get("time", "0")) for c in cases)
    node = ET.SubElement(parent, "testsuite", name=name, tests=str(len(cases)), failures=str(failures),
                         errors=str(errors), skipped="0", time=f"{time:.3f}")
    node.extend(cases)


def junit_xml(suite: str, rows: list[dict], sources: list[str], findings: list[Finding]) -> bytes:
    """The report's bytes. `rows`: the run's trial rows (source = label, optional wall_s)."""
    by_key = {f.key: f for f in findings if f.key is not None}
    cases = []
    for row in sorted((r for r in rows if r["source"] in sources), key=trial_key):
        case = ET.Element("testcase", classname=f"regress.{suite}.{row['source']}",
                          name=f"{row['scene']}.trial{row['trial']}.seed{row['seed']}",
                          time=f"{float(row.get('wall_s') or 0.0):.3f}")
        finding = by_key.get(trial_key(row))
        if finding is not None:
            tag = "error" if finding.kind == "error" else "failure"
            ET.SubElement(case, tag, message=finding.message, type=f"regress.{finding.kind}").text = \
                finding.message if tag == "failure" else (row.get("detail") or finding.message)
        ET.SubElement(case, "system-out").text = (f"outcome {describe(row)}, {row.get('time_s', 0):.1f} s simulated, "
                                                  f"path {row.get('path_length', 0):.2f} m")
        cases.append(case)
    rate = {f.source: f for f in findings if f.kind == "rate"}
    rate_cases = []
    for source in sources:
        case = ET.Element("testcase", classname=f"regress.{suite}.rates", name=source, time="0.000")
        if source in rate:
            ET.SubElement(case, "failure", message=rate[source].message, type="regress.rate").text = \
                rate[source].message
        rate_cases.append(case)
    root = ET.Element("testsuites", name=f"{ROOT_PREFIX}{suite}")
    _suite(root, f"regress.{suite}.trials", cases)
    _suite(root, f"regress.{suite}.rates", rate_cases)
    root.set("tests", str(len(cases) + len(rate_cases)))
    root.set("failures", str(sum(int(s.get("failures")) for s in root)))
    root.set("errors", str(sum(int(s.get("errors")) for s in root)))
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


def written_here(path: Path) -> bool:
    """True when `path` is a JUnit file this module wrote (so --junit may overwrite it)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return False
    return root.tag == "testsuites" and root.get("name", "").startswith(ROOT_PREFIX)
