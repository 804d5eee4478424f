"""Fault injection: kill -9 at random points, then rerun; a full or read-only disk.

Every case checks the outcome byte for byte against an uninterrupted run and that no
stray file (a temporary, a half-written frame) is left anywhere under the output.
Kill points are drawn from a seeded generator as fractions of the uninterrupted run's
duration, so they fall on startup, rendering, trial and writing phases alike.

The small disk is a size-limited tmpfs (mounted here, as root); where mounting is not
permitted the same cases run under RLIMIT_FSIZE instead (writes past the limit fail
with EFBIG), and the test says which (see `small_disk`).
"""

from __future__ import annotations

import json
import os
import random
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
CLI = [sys.executable, "-m", "experiments.cli"]
RNG = random.Random(20260611)  # the kill points: random, and the same on every run


def _files(root: Path) -> dict[str, bytes]:
    """Every file under `root` (dot files included), by relative path."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _entries(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def _run(argv: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + argv, env=ENV, cwd=ROOT, capture_output=True, text=True, **kw)


def _timed(argv: list[str]) -> float:
    t0 = time.monotonic()
    res = _run(argv)
    assert res.returncode == 0, res.stderr
    return time.monotonic() - t0


def _kill_after(argv: list[str], seconds: float) -> None:
    """Start the command, SIGKILL its whole process group after `seconds` (or let it end)."""
    proc = subprocess.Popen(CLI + argv, env=ENV, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        proc.wait(timeout=seconds)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _kill_points(duration: float, n: int) -> list[float]:
    return sorted(RNG.uniform(0.15, 0.95) * duration for _ in range(n))


# ------------------------------------------------------------------ kill, then rerun

def test_render_killed_anywhere_then_rerun_is_identical(tmp_path):
    args = ["render", "--world", "glass_door", "--seed", "2", "--size", "212x120"]
    duration = _timed(args + ["--out", str(tmp_path / "ref" / "frame")])
    ref = _files(tmp_path / "ref")
    for i, t in enumerate(_kill_points(duration, 3)):
        parent = tmp_path / f"k{i}"
        parent.mkdir()
        _kill_after(args + ["--out", str(parent / "frame")], t)
        res = _run(args + ["--out", str(parent / "frame"), "--force"])  # --force: the kill may have come late
        assert res.returncode == 0, res.stderr
        assert _files(parent) == ref, f"kill at {t:.1f} s: rerun differs or left files"


def test_study_killed_anywhere_then_resumed_is_identical(tmp_path):
    args = ["study", "--scenes", "glass_partition", "--trials", "2", "--sources", "oracle,sensor",
            "--time-limit", "4", "--workers", "2"]
    duration = _timed(args + ["--out", str(tmp_path / "ref")])
    ref = _files(tmp_path / "ref")
    ref_rows = _rows(tmp_path / "ref")
    for i, t in enumerate(_kill_points(duration, 2)):
        out = tmp_path / f"k{i}"
        _kill_after(args + ["--out", str(out)], t)
        res = _run(args + ["--out", str(out), "--resume"])
        assert res.returncode == 0, res.stderr
        got = _files(out)
        assert sorted(got) == sorted(ref), f"kill at {t:.1f} s: stray or missing files"
        for name in ref:  # trials.jsonl holds wall times and completion order: compared by row
            if name != "trials.jsonl":
                assert got[name] == ref[name], f"kill at {t:.1f} s: {name} differs"
        assert _rows(out) == ref_rows


def _rows(out: Path) -> list[dict]:
    rows = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    return sorted(({k: v for k, v in r.items() if k != "wall_s"} for r in rows),
                  key=lambda r: (r["scene"], r["trial"], r["source"]))


def _kill_rerun_and_compare(args: list[str], tmp_path: Path, kills: int) -> None:
    """Run `args --out ref` whole, then `kills` times into a fresh --out: kill -9 at a drawn
    point, rerun the same command, and require the result byte for byte equal to ref."""
    duration = _timed(args + ["--out", str(tmp_path / "ref")])
    ref = _files(tmp_path / "ref")
    for i, t in enumerate(_kill_points(duration, kills)):
        out = tmp_path / f"k{i}"
        _kill_after(args + ["--out", str(out)], t)
        res = _run(args + ["--out", str(out)])
        assert res.returncode == 0, res.stderr
        assert _files(out) == ref, f"kill at {t:.1f} s: rerun differs or left files"


def test_gen_targeted_killed_anywhere_then_rerun_is_identical(tmp_path):
    args = ["gen-targeted", "--subset", "object", "--scenes", "1", "--views", "4", "--size", "64x48",
            "--renderer", "mujoco", "--seed", "14"]
    _kill_rerun_and_compare(args, tmp_path, kills=2)


def test_gen_data_killed_then_rerun_is_identical_and_clean(tmp_path):
    args = ["gen-data", "--frames", "4", "--views-per-world", "2", "--size", "64x48", "--worlds", "glass_door"]
    duration = _timed(args + ["--out", str(tmp_path / "ref")])
    ref = _files(tmp_path / "ref")
    out = tmp_path / "k"
    _kill_after(args + ["--out", str(out)], _kill_points(duration, 1)[0])
    (out / "frames").mkdir(parents=True, exist_ok=True)
    (out / "frames" / ".0000001.tmp-killed").mkdir(exist_ok=True)  # what a kill mid-frame leaves
    (out / "frames" / ".0000001.tmp-killed" / "rgb.png").write_bytes(b"half")
    res = _run(args + ["--out", str(out)])
    assert res.returncode == 0, res.stderr
    assert _files(out) == ref


def test_rehab_killed_anywhere_then_rerun_is_identical(tmp_path):
    data = tmp_path / "data"
    res = _run(["gen-data", "--frames", "6", "--views-per-world", "3", "--size", "96x64", "--worlds", "glass_door",
                "--label", "sensor", "--out", str(data)])
    assert res.returncode == 0, res.stderr
    before = _files(data)
    args = ["rehab", "--teacher", str(ROOT / "models" / "optigeo-student.onnx"), "--data", str(data), "--threads", "1"]
    _kill_rerun_and_compare(args, tmp_path, kills=2)
    assert _files(data) == before, "the input dataset is only read"


def test_killed_multi_worker_study_takes_its_workers_along(tmp_path):
    args = ["study", "--scenes", "glass_partition,glass_door", "--trials", "2", "--sources", "oracle",
            "--time-limit", "30", "--workers", "2", "--out", str(tmp_path / "s")]
    proc = subprocess.Popen(CLI + args, env=ENV, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        workers: list[int] = []
        while time.monotonic() < deadline and len(workers) < 2:
            time.sleep(0.5)
            workers = _children(proc.pid)
        assert len(workers) >= 2, "the study started its workers"
        time.sleep(2.0)  # into their first trials
    finally:
        proc.kill()  # SIGKILL the study alone: no cleanup code runs in it
        proc.wait()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.2)
    assert not any(_alive(p) for p in workers), "a worker outlived the killed study"


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


# ------------------------------------------------------------------ a full or read-only disk

def _mount_tmpfs(path: Path, size_kb: int) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    path.mkdir(parents=True, exist_ok=True)
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(path)], capture_output=True)
    return res.returncode == 0


@pytest.fixture
def small_disk(tmp_path):
    """(folder, limit_fn): a 512 KB tmpfs when it can be mounted (limit_fn None); else a plain
    folder and a preexec function putting RLIMIT_FSIZE at 2 KB on the command."""
    mnt = tmp_path / "disk"
    if _mount_tmpfs(mnt, 512):
        try:
            yield mnt, None
        finally:
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True)
        return

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (2048, 2048))
    mnt.mkdir()
    yield mnt, limit


def _fill(folder: Path, leave_kb: int) -> None:
    """Fill a tmpfs until about `leave_kb` are free."""
    st = os.statvfs(folder)
    free = st.f_bavail * st.f_frsize
    (folder / "filler").write_bytes(b"\0" * max(0, free - leave_kb * 1024))


def _run_limited(argv, limit) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + argv, env=ENV, cwd=ROOT, capture_output=True, text=True, preexec_fn=limit)


def test_a_full_disk_is_one_line_exit_2_and_nothing_half_written(small_disk, tmp_path):
    disk, limit = small_disk
    if limit is None:
        _fill(disk, 2)  # room for the claim (a folder is writable), not for the outputs
    before = _entries(disk)
    cleargrasp = ROOT / "data" / "cleargrasp-real-d435"
    cases = [
        (["eval", "--model", "sensor", "--data", str(cleargrasp), "--json", str(disk / "res.json")], "res.json"),
        (["render", "--world", "glass_door", "--size", "212x120", "--out", str(disk / "frame")], "frame"),
        (["study", "--scenes", "glass_partition", "--trials", "1", "--sources", "oracle", "--time-limit", "2",
          "--out", str(disk / "study")], "study"),
    ]
    for argv, name in cases:
        res = _run_limited(argv, limit)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2, res.stderr
        assert "error:" in lines[-1] and name in lines[-1] and "cannot write" in lines[-1], lines
        assert "Traceback" not in res.stderr
        left = [e for e in _entries(disk) if e not in before]
        if name == "study":  # what it wrote is whole (atomic); no temporary is left
            assert not [e for e in left if Path(e).name.startswith(".") and ".tmp" in e], left
            for e in left:
                if e.endswith(".json"):
                    json.loads((disk / e).read_text())
        else:
            assert left == [], f"{name}: half-written {left}"
    print(f"small disk: {'tmpfs 512 KB' if limit is None else 'RLIMIT_FSIZE 2 KB'}")


def test_a_read_only_disk_is_refused_before_any_work(small_disk):
    disk, limit = small_disk
    if limit is not None:
        pytest.skip("needs a read-only mount (root with mount); RLIMIT_FSIZE cannot make a folder read-only")
    assert subprocess.run(["mount", "-o", "remount,ro", str(disk)], capture_output=True).returncode == 0
    t0 = time.monotonic()
    res = _run(["eval", "--model", "sensor", "--data", str(ROOT / "data" / "cleargrasp-real-d435"),
                "--json", str(disk / "res.json")])
    assert res.returncode == 2 and "not writable" in res.stderr and str(disk) in res.stderr, res.stderr
    res = _run(["render", "--world", "glass_door", "--out", str(disk / "a" / "frame")])
    assert res.returncode == 2 and "not writable" in res.stderr, res.stderr
    assert time.monotonic() - t0 < 60 and _entries(disk) == []
