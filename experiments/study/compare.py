"""Compare two studies trial by trial:
`python -m experiments.study.compare NEW.jsonl REF.jsonl [--subset]`.

Every field of a trial row counts except how it was run (`wall_s`, `git`); rows of
format 1 are upgraded first (a give-up filed as a timeout is `gave_up`, whose detail
string then differs by design). This is the check that a refactor reproduces a shipped
study: exit 0 when NEW and REF hold the same trials, each identical (with `--subset`:
when every trial of NEW is in REF and identical, e.g. a shorter rerun of a long study).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from experiments.study.formats import upgrade_row

IGNORED = ("wall_s", "git")


def _rows(path: str | Path) -> dict[tuple, dict]:
    rows = {}
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        if line.strip():
            try:
                row = upgrade_row(json.loads(line))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{n}: not JSON ({exc})") from None
            rows[(row["scene"], row["trial"], row["source"])] = row
    return rows


def compare_trials(new: str | Path, ref: str | Path, subset: bool = False) -> tuple[int, list[str]]:
    """(identical trials, one line per trial that differs, or is in only one of the two;
    with `subset`, trials of `ref` missing from `new` are fine)."""
    ref_rows, new_rows, same = _rows(ref), _rows(new), 0
    diffs = [] if subset else [f"{key}: not in {new}" for key in ref_rows if key not in new_rows]
    for key, row in new_rows.items():
        old = ref_rows.get(key)
        if old is None:
            diffs.append(f"{key}: not in {ref}")
            continue
        fields = sorted((set(row) | set(old)) - set(IGNORED))
        bad = [k for k in fields if row.get(k) != old.get(k)
               and not (k == "detail" and old.get("outcome") == "gave_up")]
        if bad:
            diffs.append(f"{key}: " + ", ".join(f"{k} {old.get(k)!r} -> {row.get(k)!r}" if k != "path" else "path"
                                                for k in bad))
        else:
            same += 1
    return same, diffs


def main(argv: list[str]) -> int:
    subset = "--subset" in argv
    files = [a for a in argv if a != "--subset"]
    if len(files) != 2:
        print(" ".join(__doc__.splitlines()[:2]), file=sys.stderr)
        return 2
    same, diffs = compare_trials(*files, subset=subset)
    for d in diffs:
        print("DIFF", d)
    print(f"{same} identical, {len(diffs)} differ (every field but {', '.join(IGNORED)})")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
