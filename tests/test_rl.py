"""The PPO baseline: seeded training artefacts, evaluation against a random policy on the
same worlds, the policy as a study controller, bad input."""

import json
import re

import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="the rl extra is not installed (pip install -e '.[rl]')")
import torch  # noqa: E402

from experiments.cli import main  # noqa: E402
from experiments.rl.config import PPOConfig  # noqa: E402
from experiments.rl.train import train  # noqa: E402
from experiments.study.trial import trial_seed  # noqa: E402

torch.set_num_threads(1)
TINY = dict(timesteps=16, n_envs=1, n_steps=16, batch_size=16, n_epochs=1, checkpoint_every=16, time_limit=5.0)


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo")
    result = train(PPOConfig(**TINY), out, progress_bar=False)
    return out, result


def test_training_writes_policy_config_checkpoints_and_logs_and_is_seeded(policy, tmp_path):
    from stable_baselines3 import PPO

    out, result = policy
    assert result.timesteps == 16 and result.model == out / "model.zip"
    for name in ("model.zip", "env.json", "train_config.json"):
        assert (out / name).is_file(), name
    assert list((out / "checkpoints").glob("model_16_steps.zip"))
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    env = json.loads((out / "env.json").read_text())
    assert env["normalized_actions"] is True and env["include_costmap"] is True and env["action_repeat"] == 2
    again = train(PPOConfig(**TINY), tmp_path / "again", progress_bar=False)
    a = PPO.load(out / "model.zip", device="cpu").policy.state_dict()
    b = PPO.load(again.model, device="cpu").policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _eval(capsys, tmp_path, policy_arg: str, name: str) -> tuple[list[str], dict]:
    out = tmp_path / f"{name}.json"
    assert main(["rl", "eval", "--policy", policy_arg, "--scene", "glass_obstacles", "--trials", "2",
                 "--time-limit", "4", "--out", str(out)]) == 0
    return capsys.readouterr().out.splitlines(), json.loads(out.read_text())


def test_eval_of_ppo_and_random_runs_the_same_seeded_worlds(policy, capsys, tmp_path):
    out, _ = policy
    lines, ppo = _eval(capsys, tmp_path, str(out / "model.zip"), "ppo")
    _, rnd = _eval(capsys, tmp_path, "random", "random")
    _, rnd2 = _eval(capsys, tmp_path, "random", "random2")
    assert re.search(r"success \d/2 = .*% \(95% CI .*\)", lines[-1])
    seeds = [trial_seed(0, i) for i in range(2)]
    assert [e["world_seed"] for e in ppo["episodes"]] == [e["world_seed"] for e in rnd["episodes"]] == seeds
    assert rnd["episodes"] == rnd2["episodes"]  # the random policy is seeded too
    assert sum(ppo["outcomes"].values()) == ppo["trials"] == 2
    lo, hi = ppo["ci95"]
    assert 0.0 <= lo <= ppo["success"] / 2 <= hi <= 1.0


def test_policy_in_the_trial_loop_acts_as_in_the_environment(policy):
    """The study's `--controller ppo:PATH` (run_trial with the driver) and an env rollout of
    the same policy on the same world give the same path."""
    import experiments.rl.driver  # noqa: F401  (registers the ppo: loader of the study)
    from experiments.rl.evaluate import evaluate
    from experiments.study.trial import TrialConfig, run_trial

    out, _ = policy
    path = str(out / "model.zip")
    record = run_trial("glass_obstacles", 0, "oracle", TrialConfig(time_limit=4.0, controller=f"ppo:{path}"))
    result = evaluate(path, "glass_obstacles", 1, source="oracle", time_limit=4.0, progress=False)
    episode = result.episodes[0]
    assert record.outcome == episode["outcome"]
    assert record.path_length == round(episode["path_length"], 4) and record.path_length > 0


def test_driver_holds_each_action_for_the_trained_repeat(policy):
    from experiments.rl.driver import PolicyDriver, load_driver
    from experiments.study.episode import Episode
    from experiments.study.trial import TrialConfig

    out, _ = policy
    assert load_driver(out / "model.zip").cfg.action_repeat == 2
    calls = []
    driver = PolicyDriver(lambda obs: calls.append(obs) or np.array([1.0, -1.0]), load_driver(out / "model.zip").cfg)
    episode = Episode("glass_obstacles", 3, "oracle", TrialConfig())
    try:
        for _ in range(6):
            cmd = driver(episode, *episode.perceive())
            episode.advance(cmd)
    finally:
        episode.close()
    assert len(calls) == 3 and set(calls[0]) == {"goal", "costmap"}
    assert cmd.vx == pytest.approx(0.5) and cmd.wz == pytest.approx(-1.0)  # [-1, 1] scaled to the limits


def test_bad_input_exits_2_and_creates_nothing(policy, tmp_path, capsys):
    out, _ = policy
    assert main(["rl", "eval", "--policy", str(tmp_path / "none.zip"), "--trials", "1"]) == 2
    assert "none.zip" in capsys.readouterr().err
    assert main(["rl", "eval", "--policy", "random", "--trials", "0"]) == 2
    assert main(["rl", "eval", "--policy", "random", "--scene", "glass_tunnel"]) == 2
    assert "glass_tunnel" in capsys.readouterr().err
    assert main(["rl", "eval", "--policy", "random", "--nav-profile", "ros1"]) == 2
    assert "ros1" in capsys.readouterr().err
    assert main(["rl", "train", "--timesteps", "0", "--out", str(tmp_path / "t")]) == 2
    assert main(["rl", "train", "--source", "lidar", "--out", str(tmp_path / "t")]) == 2
    assert not (tmp_path / "t").exists()
    assert main(["rl", "train", "--out", str(out)]) == 2  # a model.zip is there already
    assert "nothing was changed" in capsys.readouterr().err  # never trained over
    with pytest.raises(ValueError, match="batch_size"):
        PPOConfig(n_steps=100, n_envs=1, batch_size=64)
