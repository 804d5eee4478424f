"""The benchmark commands run and print one row per measured configuration
(their numbers are quoted from real runs, never asserted here)."""

import json

from experiments.cli import main


def test_bench_sim_prints_a_row_per_scene(capsys):
    assert main(["bench", "sim", "--scenes", "glass_partition", "--frames", "2", "--blocks", "1",
                 "--size", "106x60"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines() if line.startswith("glass_partition")]
    assert len(rows) == 1
    obs_per_s, bare_per_s, ratio = map(float, rows[0][2:5])
    assert obs_per_s > 0 and bare_per_s > 0 and 0 < ratio


def test_bench_model_writes_its_rows(tmp_path, capsys):
    out = tmp_path / "rows.json"
    assert main(["bench", "model", "--models", "optigeo-r18", "--tokens", "100", "--precision", "fp32",
                 "--runtime", "torch,onnxruntime", "--repeats", "1", "--warmup", "0", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert {r["runtime"] for r in rows} == {"torch", "onnxruntime"}
    assert all(r["latency_ms"] > 0 and r["params_M"] > 1 for r in rows)


def test_bench_model_times_a_shipped_file_per_network_and_per_frame(tmp_path):
    """--onnx: the shipped student as it is, the network alone and a whole 106x60 frame."""
    out = tmp_path / "rows.json"
    assert main(["bench", "model", "--onnx", "student", "--frame", "106x60", "--repeats", "1", "--warmup", "0",
                 "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["model"], r["runtime"]) for r in rows] == [("optigeo-student.onnx", "onnxruntime"),
                                                          ("optigeo-student.onnx", "frame")]
    assert rows[1]["input"] == "60x106" and all(r["latency_ms"] > 0 and r["file_MB"] > 0 for r in rows)


def test_bench_bad_input_exit_2(capsys):
    assert main(["bench", "sim", "--scenes", "glass_tunnel"]) == 2
    assert main(["bench", "model", "--models", "optigeo-xxl"]) == 2
    assert main(["bench", "model", "--onnx", "missing.onnx"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_bench_pbr_unknown_scene_exit_2(capsys):
    assert main(["bench", "pbr", "--scenes", "glass_tunnel"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "glass_tunnel" in err
