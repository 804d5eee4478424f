"""The shipped student reproduces its model card.

`models/optigeo-student.card.json` records the exact `gen-data` arguments of a small
held-out split (fixed world seeds, never trained on) and the metrics the pipeline measured
on it. Regenerating that split and evaluating the shipped ONNX must give the same numbers:
a retrained, re-exported or corrupted file, or a change in rendering or evaluation that
moves them, fails here.
"""

import json
from pathlib import Path

import pytest

from experiments.datagen.gen_data import seed_split
from experiments.pipeline.card import verify_card
from experiments.pipeline.runner import run_child
from optigeo.atomic import file_sha256

MODELS = Path(__file__).resolve().parents[1] / "models"
CARD, ONNX = MODELS / "optigeo-student.card.json", MODELS / "optigeo-student.onnx"


def test_card_describes_the_shipped_file():
    card = json.loads(CARD.read_text())
    assert card["onnx"]["sha256"] == file_sha256(ONNX)
    assert card["onnx"]["bytes"] == ONNX.stat().st_size <= 30 * 2**20
    assert card["model_overrides"].get("output") == "metric"
    assert card["pipeline"]["command"].startswith("optigeo pipeline --config experiments/configs/")


def test_check_split_seeds_are_not_trained_on():
    card = json.loads(CARD.read_text())
    check = card["check"]["gen_data"]
    assert seed_split(check["seed"], -(-check["frames"] // check["views-per-world"])) == "heldout"
    config = card["pipeline"]["config"]
    tuned = config.get("finetune", [])
    tuned = tuned if isinstance(tuned, list) else [tuned]
    stages = [config["teacher"], config["student"], *tuned]
    trained = {n for s in stages for n in s["data"] if n != "rehab"} | {config["rehab"]["data"]}
    trained |= {s["rehab"] for s in tuned if "rehab" in s}
    trained |= {n for a in config.get("ablations", {}).values() for n in a.get("student_data", [])} - {"rehab"}
    assert {"real", "synthetic", "targeted"} <= trained <= set(card["data"])
    for name in trained:  # every trained world seed in gen-data's training range, away from the study's
        args = card["data"][name]["args"]
        groups = -(-args["frames"] // args["views-per-world"]) if "frames" in args else args["scenes"]
        assert seed_split(args["seed"], groups) == "train", name


def test_shipped_onnx_reproduces_its_card_metrics(tmp_path):
    bad = verify_card(CARD, ONNX, tmp_path, run_child)
    assert bad == [], "\n".join(bad)


def test_verify_card_catches_a_different_model(tmp_path, ramp_onnx):
    bad = verify_card(CARD, ramp_onnx(tmp_path / "ramp.onnx", "metric"), tmp_path / "work", run_child)
    assert bad, "a different model matched the shipped card"


def test_verify_card_needs_a_check_split(tmp_path):
    card = json.loads(CARD.read_text())
    card["check"] = None
    path = tmp_path / "card.json"
    path.write_text(json.dumps(card))
    with pytest.raises(ValueError, match="no check split"):
        verify_card(path, ONNX, tmp_path / "work", run_child)
