"""The gymnasium environment: API checkers on every id, seeded determinism, vector envs,
reward terms, the classical stack through the residual option, bad input."""

import functools
import math

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the rl extra is not installed (pip install -e '.[rl]')")
import experiments.gym  # noqa: E402, F401  (registers the ids)
from experiments.gym import ENV_IDS, GlassNavEnv, make_env  # noqa: E402
from experiments.gym.observation import egocentric_costmap, goal_vector  # noqa: E402
from experiments.gym.reward import Potential, geodesic_field  # noqa: E402
from planners.costmap import CostGrid  # noqa: E402
from planners.types import LETHAL_OBSTACLE  # noqa: E402

FORWARD = np.array([0.5, 0.0], dtype=np.float32)


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_every_registered_id_passes_gymnasium_and_sb3_checkers(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, render_mode="rgb_array")
    try:
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)
        assert env.unwrapped.metadata["render_fps"] == 10.0
        assert set(env.observation_space.spaces) == {"goal", "costmap"}
        assert env.observation_space["costmap"].dtype == np.uint8
    finally:
        env.close()


def test_full_observation_and_residual_mode_pass_the_checker():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("optigeo/GlassNav-GlassDoor-v0", include_rgb=True, include_depth=True, controller="residual",
                   action_repeat=2, render_mode="rgb_array")
    try:
        check_env(env.unwrapped)
        obs, _ = env.reset(seed=3)
        assert obs["rgb"].shape == (240, 424, 3) and obs["rgb"].dtype == np.uint8
        assert obs["depth"].shape == (240, 424) and obs["depth"].dtype == np.float32
        assert (obs["depth"] > 0).mean() > 0.5  # the d435 model returns most pixels
        assert obs["nav_cmd"].shape == (2,)
        frame = env.render()
        assert frame.shape == (240, 4 * 424, 3) and frame.dtype == np.uint8
        assert env.unwrapped.metadata["render_fps"] == 5.0
    finally:
        env.close()


def _rollout(seed: int, steps: int, **kwargs):
    env = make_env("optigeo/GlassNav-v0", include_depth=True, **kwargs)
    try:
        out = [env.reset(seed=seed)]
        for i in range(steps):
            a = np.array([0.5, 0.6 * math.sin(0.3 * i)], dtype=np.float32)
            out.append(env.step(a))
            if out[-1][2] or out[-1][3]:
                break
        return out
    finally:
        env.close()


def test_seeded_rollout_with_fixed_actions_is_identical_twice():
    from gymnasium.utils.env_checker import data_equivalence

    a, b = _rollout(11, 12), _rollout(11, 12)
    assert len(a) == len(b) == 13
    assert data_equivalence(a, b, exact=True)
    c = _rollout(12, 2)
    assert c[0][1]["world_seed"] != a[0][1]["world_seed"]  # another seed draws another world


def test_four_envs_under_async_vector_env_match_single_envs():
    fns = [functools.partial(make_env, "optigeo/GlassNav-GlassObstacles-v0", source="oracle") for _ in range(4)]
    venv = gym.vector.AsyncVectorEnv(fns, context="spawn")  # forking a process that rendered hangs EGL
    try:
        obs, infos = venv.reset(seed=[0, 1, 2, 3])
        for _ in range(3):
            obs, rewards, terminated, truncated, infos = venv.step(np.tile(FORWARD, (4, 1)))
        assert obs["costmap"].shape == (4, 1, 64, 64) and obs["goal"].shape == (4, 2)
        assert len(set(infos["world_seed"].tolist())) == 4
    finally:
        venv.close()
    single = make_env("optigeo/GlassNav-GlassObstacles-v0", source="oracle")
    try:
        single.reset(seed=2)
        for _ in range(3):
            o, r, *_ = single.step(FORWARD)
        np.testing.assert_array_equal(o["costmap"], obs["costmap"][2])
        np.testing.assert_array_equal(o["goal"], obs["goal"][2])
        assert r == rewards[2]
    finally:
        single.close()


def test_reward_is_the_sum_of_its_terms_and_a_collision_terminates():
    # straight ahead at full speed: the first glass obstacle blocks the straight line
    env = GlassNavEnv(scene="glass_obstacles", world_seed=0, source="oracle", action_repeat=5, time_limit=60.0)
    try:
        env.reset(seed=0)
        for _ in range(60):
            _, reward, terminated, truncated, info = env.step(FORWARD)
            terms = [info[k] for k in ("reward_progress", "reward_collision", "reward_time", "reward_goal")]
            assert reward == pytest.approx(sum(terms), abs=1e-12)
            if terminated or truncated:
                break
        assert terminated and not truncated
        assert info["outcome"] == "collision" and info["reward_collision"] == -env.cfg.collision_penalty
        assert info["collided_with"] and not info["is_success"]
    finally:
        env.close()


def test_residual_zero_action_is_the_classical_stack_of_the_trial():
    from experiments.study.trial import TrialConfig, run_trial, trial_seed

    limit = 8.0
    record = run_trial("glass_partition", 0, "sensor", TrialConfig(time_limit=limit))
    env = GlassNavEnv(scene="glass_partition", world_seed=trial_seed(0, 0), source="sensor", controller="residual",
                      time_limit=limit)
    try:
        env.reset(seed=0)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
            done = terminated or truncated
    finally:
        env.close()
    assert info["outcome"] == record.outcome
    assert round(info["path_length"], 4) == record.path_length > 0.5
    assert [round(v, 3) for v in info["pose"][:2]] == record.path[-1]


def test_bad_arguments_raise_value_error_naming_them():
    cases = {"scene": dict(scene="glass_tunnel"), "bogus": dict(bogus=1), "source": dict(source="lidar"),
             "d999": dict(sensor="d999"), "costmap_size": dict(costmap_size=4),
             "controller": dict(controller="mpc"), "time_limit": dict(time_limit=0.1),
             "world_seed": dict(world_seed=-1), "render_mode": dict(render_mode="ansi")}
    for name, kwargs in cases.items():
        with pytest.raises(ValueError, match=name):
            gym.make("optigeo/GlassNav-v0", **kwargs)
    env = GlassNavEnv()
    with pytest.raises(ValueError, match="scene"):
        env.reset(options={"scene": "glass_tunnel"})
    with pytest.raises(ValueError, match="warp"):
        env.reset(options={"warp": 1})
    env.close()


def test_egocentric_costmap_puts_ahead_up_and_east_right_when_facing_north():
    costs = np.zeros((100, 100), np.uint8)
    costs[49:52, 64:67] = LETHAL_OBSTACLE  # 5 cm cells from (0, 0): x 3.20-3.35 m, y 2.45-2.60 m
    grid = CostGrid(costs, (0.0, 0.0), 0.05)

    def lethal(yaw):
        crop = egocentric_costmap(grid, (2.525, 2.525, yaw), 20, 0.1)
        assert crop.shape == (1, 20, 20) and crop.dtype == np.uint8
        return {tuple(int(v) for v in rc) for rc in np.argwhere(crop[0] == LETHAL_OBSTACLE)}

    assert lethal(0.0) == {(2, 9), (2, 10)}  # 0.75 m ahead: row 2 of 20, the two centre columns
    assert lethal(math.pi / 2) == {(9, 17), (10, 17)}  # facing north, east is to the right
    assert egocentric_costmap(grid, (0.0, 0.0, 0.0), 8, 0.1)[0, 7, 0] == LETHAL_OBSTACLE  # off the map
    distance, bearing = goal_vector((0.0, 0.0, math.pi / 2), (-1.0, 0.0))
    assert distance == pytest.approx(1.0) and bearing == pytest.approx(math.pi / 2)  # west is left of north


def test_geodesic_potential_goes_around_a_wall():
    occ = np.zeros((60, 60), bool)
    occ[:50, 30] = True  # wall x = 1.5 m from y = 0 to 2.5 m, a gap above
    pot = Potential("geodesic", (2.5, 0.5), occ, (0.0, 0.0), 0.05, clearance=0.1)
    straight = math.hypot(2.0, 0.0)
    around = pot(0.5, 0.5)
    assert around > straight + 3.0  # up to the gap at y > 2.6 m and back down
    assert pot(2.4, 0.5) == pytest.approx(0.1, abs=0.05)  # within a cell of the true 0.1 m
    assert Potential("euclidean", (2.5, 0.5))(0.5, 0.5) == pytest.approx(straight)
    walled = np.zeros((20, 20), bool)
    walled[:, 10] = True
    field = geodesic_field(walled, 0.05, (5, 15), 0.0)
    assert field[5, 2] == pytest.approx(field[5, 11] + 9 * 0.05)  # walled off: nearest reached cell + straight


def test_bench_env_prints_steps_per_second(capsys):
    from experiments.cli import main

    assert main(["bench", "env", "--steps", "5"]) == 0
    out = capsys.readouterr().out
    assert "source=sensor 424x240" in out and "env steps/s" in out
    assert main(["bench", "env", "--steps", "0"]) == 2


def test_actions_map_onto_the_robot_limits():
    from experiments.gym.config import GlassNavConfig
    from experiments.gym.observation import action_space, to_command
    from planners.types import Command

    physical = GlassNavConfig()
    assert action_space(physical).low.tolist() == [-0.5, -1.0] and action_space(physical).high.tolist() == [0.5, 1.0]
    assert to_command([2.0, -3.0], physical) == Command(0.5, -1.0)  # clipped to the limits
    forward = GlassNavConfig(normalized_actions=True, reverse=False)
    assert to_command([-1.0, 0.0], forward) == Command(0.0, 0.0)
    assert to_command([0.0, 0.5], forward) == Command(0.25, 0.5)
    assert to_command([1.0, 1.0], forward) == Command(0.5, 1.0)
    residual = GlassNavConfig(controller="residual")
    assert action_space(residual).low.tolist() == [-0.5, -1.0]
    assert to_command([0.2, -0.5], residual, Command(0.4, 0.2)) == pytest.approx(Command(0.5, -0.3))
    with pytest.raises(ValueError, match="action"):
        to_command([np.nan, 0.0], physical)
