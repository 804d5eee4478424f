"""`optigeo bench model`: the paper's efficiency table (tab:efficiency_all) on this machine.

Columns: params (M), peak memory (MB), median and mean latency (ms) after warm-up,
FPS (= 1000 / median latency), for models x tokens x precision x runtime.

Method (each configuration runs in a fresh subprocess so one cannot inflate the next):
- Input: a fixed random image (1, 3, H, W), (H, W) = size_for_tokens(tokens, aspect).
  Latency is the network forward only (no resize / post-processing), wall clock.
- torch: random-initialised `build_model(name)` (weights do not change the cost),
  eval + inference_mode; fp32, or bf16/fp16 via CPU autocast.
- onnxruntime: the model exported by `optigeo.export` (fp32 only), CPU provider;
  the worker imports onnxruntime without torch, like a deployment.
- `--onnx M.onnx` (or `student`, the shipped model) times exported files as they are:
  the network alone ("onnxruntime") and what a depth source pays per camera frame
  ("frame": `OnnxDepthModel.infer` on a `--frame` RGB image, default the study's
  424x240 camera, resize in and out and the shift solve included; `points=False`, as the
  depth sources call it).
- Peak memory = peak RSS (VmHWM, reset through /proc/self/clear_refs) during model
  load + warm-up + timed runs, minus the RSS just before the model was loaded:
  weights + activations + framework workspace. The paper's column is peak
  *allocated GPU* memory, so only the trend compares.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HELP = "benchmark model params / peak memory / latency / FPS (paper efficiency table)"
PRECISIONS = ("fp32", "bf16", "fp16")
RUNTIMES = ("torch", "onnxruntime")
FILE_RUNTIMES = ("onnxruntime", "frame")  # rows of an --onnx file
# The paper's rows for OptiGeo (GPU; supplement "Efficiency Analysis", table "Efficiency comparison").
PAPER_ROWS = [
    {"model": "OptiGeo (paper, GPU)", "precision": "fp32", "tokens": 3600, "params_M": 30.1,
     "peak_mem_MB": 1130.0, "latency_ms": 105.50, "fps": 9.48},
    {"model": "OptiGeo (paper, GPU)", "precision": "fp16", "tokens": 1000, "params_M": 30.1,
     "peak_mem_MB": 420.0, "latency_ms": 32.77, "fps": 30.52},
]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--models", default=None, help="comma list of model presets (default optigeo-s, or none "
                                                       "with --onnx)")
    parser.add_argument("--onnx", default=None, help="comma list of exported .onnx files ('student' = the shipped "
                                                     "model), timed as they are")
    parser.add_argument("--frame", default="424x240", help="WxH of the camera frame of the 'frame' rows "
                                                           "(default 424x240, the study camera)")
    parser.add_argument("--tokens", default="1000", help="comma list of token budgets (e.g. 1000,3600)")
    parser.add_argument("--precision", default="fp32", help=f"comma list of {PRECISIONS}")
    parser.add_argument("--runtime", default="torch", help=f"comma list of {RUNTIMES}")
    parser.add_argument("--repeats", type=int, default=10, help="timed runs per configuration (default 10)")
    parser.add_argument("--warmup", type=int, default=3, help="untimed warm-up runs (default 3)")
    parser.add_argument("--threads", type=int, default=1,
                        help="intra-op threads (default 1: torch's OpenMP pool stalls on a shared, loaded CPU)")
    parser.add_argument("--aspect", type=float, default=1280 / 720, help="input W/H (default ClearGrasp 16:9)")
    parser.add_argument("--json", default=None, metavar="PATH", help="also write the rows as JSON")
    parser.add_argument("--force", action="store_true", help="overwrite an earlier --json of this command")


def _rss_kb(key: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"/proc/self/status has no {key}")


def _reset_peak() -> None:
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")


def _time(fn, warmup: int, repeats: int) -> list[float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1000.0)
    return times


def worker(job: dict) -> dict:
    """Measure one configuration in this process; returns latency list and memory."""
    import numpy as np

    x = np.random.default_rng(0).random((1, 3, job["height"], job["width"]), dtype=np.float32)
    if job["runtime"] == "frame":
        from optigeo.runtime import OnnxDepthModel
        from sim.camera import CameraSpec

        camera = CameraSpec(job["frame_width"], job["frame_height"])
        rgb = (np.random.default_rng(0).random((camera.height, camera.width, 3)) * 255).astype(np.uint8)
        base = _rss_kb("VmRSS")
        _reset_peak()
        model = OnnxDepthModel(job["onnx"], threads=job["threads"])
        times = _time(lambda: model.infer(rgb, camera.K, points=False), job["warmup"], job["repeats"])
    elif job["runtime"] == "onnxruntime":
        import onnxruntime as ort

        base = _rss_kb("VmRSS")
        _reset_peak()
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = job["threads"]
        opts.inter_op_num_threads = 1
        sess = ort.InferenceSession(job["onnx"], opts, providers=["CPUExecutionProvider"])
        times = _time(lambda: sess.run(None, {"image": x}), job["warmup"], job["repeats"])
    else:
        import torch

        import timm  # noqa: F401  (imported before the baseline: library code is not model memory)

        from optigeo.models import build_model

        torch.set_num_threads(job["threads"])
        xt = torch.from_numpy(x)
        base = _rss_kb("VmRSS")
        _reset_peak()
        model = build_model(job["model"]).eval()
        dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(job["precision"])

        def step():
            with torch.inference_mode(), torch.autocast("cpu", dtype=dtype or torch.bfloat16,
                                                        enabled=dtype is not None):
                model(xt)
        times = _time(step, job["warmup"], job["repeats"])
    return {"times_ms": times, "peak_mem_MB": (_rss_kb("VmHWM") - base) / 1024.0}


def _run_worker(job: dict) -> dict:
    repo = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=repo + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run([sys.executable, "-m", "experiments.bench.model", json.dumps(job)],
                         capture_output=True, text=True, env=env, cwd=repo)
    if res.returncode != 0:
        tail = res.stderr.strip().splitlines()[-1] if res.stderr.strip() else "no output"
        raise RuntimeError(f"bench worker failed for {job['model']} {job['runtime']} {job['precision']}: {tail}")
    return json.loads(res.stdout.strip().splitlines()[-1])


COMMAND = "bench model"


def _split(text: str, valid: tuple[str, ...] | None, what: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in items if valid is not None and t not in valid]
    if bad or not items:
        raise ValueError(f"--{what}: {bad or text!r} not valid; choose from {list(valid or [])}")
    return items


def benchmark(models: list[str], tokens: list[int], precisions: list[str], runtimes: list[str],
              repeats: int = 10, warmup: int = 3, threads: int = 1, aspect: float = 16 / 9) -> list[dict]:
    """One row per configuration (onnxruntime rows only for fp32)."""
    import numpy as np
    import torch

    from optigeo.export import ExportConfig, export_onnx
    from optigeo.augment import size_for_tokens
    from optigeo.models import build_model, count_parameters

    if repeats < 1 or warmup < 0:
        raise ValueError(f"--repeats must be >= 1 and --warmup >= 0, got {repeats}, {warmup}")
    torch.set_num_threads(threads)
    rows = []
    with tempfile.TemporaryDirectory(prefix="optigeo-bench-") as tmp:
        for name in models:
            model = build_model(name)
            params = count_parameters(model)["total"] / 1e6
            for t in tokens:
                h, w = size_for_tokens(t, aspect, model.config.patch_size)
                for rt in runtimes:
                    for prec in precisions:
                        job = dict(model=name, tokens=t, height=h, width=w, runtime=rt, precision=prec,
                                   threads=threads, warmup=warmup, repeats=repeats)
                        if rt == "onnxruntime":
                            if prec != "fp32":
                                continue  # the exported graph is fp32
                            job["onnx"] = str(Path(tmp) / f"{name}-{t}.onnx")
                            if not os.path.exists(job["onnx"]):
                                export_onnx(model, job["onnx"], ExportConfig(tokens=t, aspect=aspect))
                        m = _run_worker(job)
                        med = float(np.median(m["times_ms"]))
                        rows.append({"model": name, "runtime": rt, "precision": prec, "tokens": t,
                                     "input": f"{h}x{w}", "params_M": round(params, 2),
                                     "peak_mem_MB": round(m["peak_mem_MB"], 1), "latency_ms": round(med, 2),
                                     "latency_mean_ms": round(float(np.mean(m["times_ms"])), 2),
                                     "fps": round(1000.0 / med, 2), "repeats": repeats, "threads": threads})
    return rows


def benchmark_files(paths: list[str], frame: tuple[int, int], repeats: int = 10, warmup: int = 3,
                    threads: int = 1) -> list[dict]:
    """Rows for exported ONNX files: the network alone, then one whole camera frame."""
    import numpy as np

    from optigeo.runtime import OnnxDepthModel

    rows = []
    for path in paths:
        model = OnnxDepthModel(path, threads=1)  # reads and checks the file's contract and input size
        size = os.path.getsize(path) / 2**20
        for rt in FILE_RUNTIMES:
            job = dict(model=path, height=model.height, width=model.width, runtime=rt, precision="fp32",
                       onnx=path, frame_width=frame[0], frame_height=frame[1], threads=threads, warmup=warmup,
                       repeats=repeats)
            m = _run_worker(job)
            med = float(np.median(m["times_ms"]))
            rows.append({"model": Path(path).name, "runtime": rt, "precision": "fp32", "tokens": 0,
                         "input": f"{model.height}x{model.width}" if rt == "onnxruntime" else f"{frame[1]}x{frame[0]}",
                         "file_MB": round(size, 1), "params_M": float("nan"),
                         "peak_mem_MB": round(m["peak_mem_MB"], 1), "latency_ms": round(med, 2),
                         "latency_mean_ms": round(float(np.mean(m["times_ms"])), 2),
                         "fps": round(1000.0 / med, 2), "repeats": repeats, "threads": threads})
    return rows


def format_rows(rows: list[dict]) -> str:
    cols = [("model", 22, "s"), ("runtime", 12, "s"), ("precision", 10, "s"), ("input", 9, "s"), ("tokens", 7, "d"),
            ("params_M", 9, ".1f"), ("peak_mem_MB", 12, ".1f"), ("latency_ms", 11, ".2f"), ("fps", 7, ".2f")]
    head = "".join(f"{c:<{w}}" if f == "s" else f"{c:>{w}}" for c, w, f in cols)
    lines = [head]
    for r in rows:
        lines.append("".join(f"{str(r.get(c, '-')):<{w}}" if f == "s" else f"{r[c]:>{w}{f}}" for c, w, f in cols))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from experiments.io import claim_output_file, write_output_json

    from planners.depth_sources import default_student
    from sim.camera import parse_size

    js = claim_output_file(args.json, COMMAND, flag="--json", force=args.force) if args.json else None
    files = [] if args.onnx is None else [os.path.abspath(default_student() if f == "student" else f)
                                          for f in _split(args.onnx, None, "onnx")]
    missing = [f for f in files if not os.path.isfile(f)]
    if missing:
        raise ValueError(f"--onnx: no such file {missing}")
    models = args.models if args.models is not None else (None if files else "optigeo-s")
    rows = [] if models is None else benchmark(
        _split(models, None, "models"), [int(t) for t in _split(args.tokens, None, "tokens")],
        _split(args.precision, PRECISIONS, "precision"), _split(args.runtime, RUNTIMES, "runtime"),
        args.repeats, args.warmup, args.threads, args.aspect)
    rows += benchmark_files(files, parse_size(args.frame), args.repeats, args.warmup, args.threads)
    print(f"this machine: CPU, {args.threads} threads, {os.cpu_count()} cores (shared), "
          f"latency = median of {args.repeats} after {args.warmup} warm-up; memory = peak RSS delta")
    print(format_rows(rows))
    print("paper (GPU, peak allocated GPU memory):")
    print(format_rows([dict(r, runtime="gpu") for r in PAPER_ROWS]))
    if js is not None:
        write_output_json(js, COMMAND, {"rows": rows, "paper": PAPER_ROWS})
    return 0


if __name__ == "__main__":  # worker mode: python -m experiments.bench.model '<job json>'
    print(json.dumps(worker(json.loads(sys.argv[1]))))
