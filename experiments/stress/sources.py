"""Named depth sources for the sweep and the regression gate: `LABEL` or `LABEL=SPEC`.

`--sources sensor,oracle,student` runs the sources of those names; the bare name
`student` is the shipped model (models/optigeo-student.onnx). `LABEL=SPEC` runs SPEC
under the name LABEL, e.g. `student=student:new.onnx` measures a new model in the
student's row, or `oracle=sensor` replaces the oracle by the raw sensor. A spec with an
'=' of its own (`oracle:scale=0.9`) is its own label.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[2]
SHIPPED_STUDENT = Path("models") / "optigeo-student.onnx"  # relative to the repository root


class Source(NamedTuple):
    """label: the row name in reports and baselines; spec: what `make_depth_source` builds."""

    label: str
    spec: str


def default_spec(label: str) -> str:
    """The spec a bare label runs: the shipped student for `student`, the label itself otherwise."""
    return f"student:{ROOT / SHIPPED_STUDENT}" if label == "student" else label


def parse_sources(text: str, flag: str = "--sources") -> tuple[Source, ...]:
    """'sensor,oracle=sensor' -> Sources; ValueError naming `flag` for an empty list, an empty
    label or spec, a label given twice or two labels running the same spec."""
    items = [s.strip() for s in text.split(",")]
    if not text.strip() or not all(items):
        raise ValueError(f"{flag} {text!r}: expected a comma-separated list of sources without empty items")
    out = []
    for item in items:
        label, sep, spec = (s.strip() for s in item.partition("="))
        if ":" in label:  # a spec with its own '=' (oracle:scale=0.9), not LABEL=SPEC: its own label
            label, sep, spec = item, "", ""
        if sep and not (label and spec):
            raise ValueError(f"{flag} {item!r}: expected LABEL=SPEC")
        out.append(Source(label, spec if sep else default_spec(label)))
    for i, s in enumerate(out):
        if s.label in [o.label for o in out[:i]]:
            raise ValueError(f"{flag}: source {s.label!r} is given twice")
        twin = [o.label for o in out[:i] if o.spec == s.spec]
        if twin:
            raise ValueError(f"{flag}: sources {twin[0]!r} and {s.label!r} both run {s.spec!r}")
    return tuple(out)


def display_spec(spec: str) -> str:
    """A spec as written in files the repository keeps: paths inside the repository relative to it."""
    name, sep, arg = spec.partition(":")
    if sep and Path(arg).is_absolute():
        try:
            return f"{name}:{Path(arg).relative_to(ROOT)}"
        except ValueError:
            pass
    return spec
