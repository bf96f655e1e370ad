"""The shipped learned rewards: every env has one, and it tracks task progress on the robot."""

from __future__ import annotations

import json
import gymnasium as gym
import numpy as np
import pytest
from scipy.stats import spearmanr

import graphirl_envs
from graphirl_envs import pretrained
from graphirl_envs.experts import expert_episode, make_expert, task_done
from graphirl_envs.wrappers import LearnedGraphReward
from reward_models.checkpoint import read_metadata
from reward_models.image.checkpoint import is_image_checkpoint, read_image_metadata

# The base envs (the -GraphIRL- ids have their reward built in: tests/test_reward_ids.py).
ALL_IDS = sorted(env_id for env_id in gym.registry
                 if env_id.startswith("GraphIRL/") and env_id not in graphirl_envs.LEARNED_REWARD_IDS)
XARM_IDS = [f"GraphIRL/{name}" for name in graphirl_envs.XARM_TASKS]
SWEEP_IDS = [i for i in ALL_IDS if "SweepToTop" in i]


def test_every_shipped_file_is_a_valid_checkpoint_with_its_scores():
    names = pretrained.available()
    assert len(names) >= 3 + 8
    for name in names:
        path = pretrained.PRETRAINED_DIR / f"{name}.safetensors"
        if is_image_checkpoint(path):  # the pixel baselines (graphirl_envs.image_wrappers)
            meta = read_image_metadata(path)
        else:
            meta = read_metadata(path)
        assert meta["format"] == "graphirl-reward"
        assert (pretrained.PRETRAINED_DIR / f"{name}.json").is_file(), name
        if name.startswith("sweep_"):  # the per-block check (rebuild_rewards.per_block_rewards)
            record = json.loads((pretrained.PRETRAINED_DIR / f"{name}.json").read_text())
            assert len(record["per_block"]["mean_reward_by_blocks"]) == 4, name


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_every_env_has_a_default_reward_that_fits_it(env_id):
    env = LearnedGraphReward(gym.make(env_id, obs_mode="state"))
    env.reset(seed=0)
    _, reward, _, _, info = env.step(env.action_space.sample())
    assert np.isfinite(reward) and "env_reward" in info


def test_sweep_default_is_the_cross_embodiment_cross_environment_reward():
    env = gym.make("GraphIRL/SweepToTop-Gripper-Diverse-v0").unwrapped
    assert pretrained.default_name(env) == "sweep_gripper_from_standard"
    meta = read_metadata(pretrained.resolve(None, env))
    sources = meta["data"]["sources"]
    assert "gripper" not in str(sources["embodiment"]).lower() and "standard" in str(sources["domain"]).lower()


def expert_curves(env_id, episodes, noise):
    env = LearnedGraphReward(gym.make(env_id, obs_mode="state"))
    curves, outcomes = [], []
    for seed in range(episodes):
        infos = expert_episode(env, make_expert(env, noise_scale=noise, seed=seed), seed=1000 + seed)
        curves.append(np.array([i["learned_reward"] for i in infos[1:]]))
        outcomes.append(task_done(infos[-1]))
    return curves, outcomes


def check_rises_and_ends_higher(env_id, episodes=8) -> float:
    """Mean Spearman correlation of the reward with time on expert successes; also
    asserts that successes end with a higher reward than failures."""
    curves, outcomes = expert_curves(env_id, episodes=episodes, noise=0.0)
    successes = [c for c, ok in zip(curves, outcomes) if ok]
    assert len(successes) >= 6
    noisy, noisy_outcomes = expert_curves(env_id, episodes=episodes, noise=2.0)
    failures = [c for c, ok in zip(noisy, noisy_outcomes) if not ok]
    assert len(failures) >= 3
    assert np.mean([c[-1] for c in successes]) > np.mean([c[-1] for c in failures]) + 0.1
    return float(np.mean([spearmanr(np.arange(len(c)), c)[0] for c in successes]))


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_shipped_xarm_reward_rises_along_expert_successes_and_ends_higher_than_failures(env_id):
    assert check_rises_and_ends_higher(env_id) >= 0.8


def test_shipped_sweep_rewards_rise_along_expert_successes_and_end_higher_than_failures():
    # One task, eight cross-embodiment settings. The MediumStick delivers its blocks in
    # two pushes and backs away from the goal in between, where the reward dips: its
    # correlation with time is the lowest (about 0.75), with task progress still high.
    rho = {env_id: check_rises_and_ends_higher(env_id, episodes=12) for env_id in SWEEP_IDS}
    assert np.mean(list(rho.values())) >= 0.8, rho
    assert min(rho.values()) >= 0.7, rho


def test_rebuild_refuses_a_data_set_without_failed_episodes_before_training(tmp_path):
    from graphirl_envs.rebuild_rewards import main

    (tmp_path / "reach" / "boxes").mkdir(parents=True)  # as `graphirl-demos all --failures 0` leaves it
    with pytest.raises(SystemExit, match=r"missing demonstration folders \[.*reach/failures/boxes'\].*--failures 30"):
        main(["--data", str(tmp_path), "--only", "xarm_reach", "--workers", "1"])


def test_rebuild_generates_only_the_missing_sets(tmp_path, monkeypatch):
    from graphirl_envs.demos import generate
    from graphirl_envs.rebuild_rewards import generate_missing_sets

    (tmp_path / "push" / "boxes").mkdir(parents=True)
    (tmp_path / "push" / "boxes" / "my_own.npz").write_bytes(b"")
    (tmp_path / "sweep" / "Standard" / "Gripper").mkdir(parents=True)
    calls = []
    monkeypatch.setattr(generate, "main", calls.append)
    generate_missing_sets({"push", "reach", "sweep"}, tmp_path, workers=1)
    assert (tmp_path / "push" / "boxes" / "my_own.npz").exists()
    assert not any("--overwrite" in call for call in calls)
    assert [c[:3] for c in calls if c[0] == "hand"] == [["hand", "--task", "reach"]]
    sweeps = {(c[2], c[4]) for c in calls if c[0] == "sweep"}
    assert len(sweeps) == 7 and ("Gripper", "Standard") not in sweeps


def test_rebuild_scores_failures_of_every_embodiment_and_the_demo_generators_expert(monkeypatch):
    import types

    from graphirl_envs import experts, rebuild_rewards

    videos = [types.SimpleNamespace(source=types.SimpleNamespace(embodiment=e), name=f"{e}{i}")
              for e in ("longstick", "mediumstick", "shortstick") for i in range(30)]
    picked = rebuild_rewards.first_of_each_source(videos, 30)
    assert len(picked) == 30 and {v.source.embodiment for v in picked} == {"longstick", "mediumstick", "shortstick"}
    assert [v.name for v in picked[:3]] == ["longstick0", "mediumstick0", "shortstick0"]

    seen = []

    def one_frame(env, expert, seed, hold=5):
        seen.append((expert.repush_cupped, expert.tall_blocks_last))
        obs, info = env.reset(seed=seed)
        return [dict(info, is_success=False)]

    monkeypatch.setattr(experts, "expert_episode", one_frame)
    reward = types.SimpleNamespace(predict=lambda boxes, visible: np.zeros(len(boxes), np.float32))
    rebuild_rewards.expert_reward_curves(reward, "GraphIRL/SweepToTop-Gripper-Diverse-v0", episodes=1, seed=0)
    assert seen == [(False, False), (False, False)]  # as the shipped rewards were scored


def test_a_shipped_name_given_to_the_reward_loader_gets_a_pointer_to_resolve():
    from reward_models.checkpoint import CheckpointError
    from reward_models.reward import LearnedReward

    with pytest.raises(CheckpointError, match=r"pass graphirl_envs.pretrained.resolve\('xarm_push'\)"):
        LearnedReward.load("xarm_push")
    assert LearnedReward.load(pretrained.resolve("xarm_push")).node_names == ("gripper", "cube", "goal")
    with pytest.raises(ValueError, match="needs the task"):
        pretrained.resolve(None)


def test_rebuilding_is_a_console_script_and_python_m_graphirl_envs_pretrained_still_runs_it():
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    assert 'graphirl-rebuild-rewards = "graphirl_envs.rebuild_rewards:main"' in (root / "pyproject.toml").read_text()
    done = subprocess.run([sys.executable, "-m", "graphirl_envs.pretrained", "--help"], cwd=root, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: graphirl-rebuild-rewards")
    # The registry is reward_models.shipped, re-exported here.
    from reward_models import shipped

    assert pretrained.available() == shipped.available() and pretrained.PRETRAINED_DIR == shipped.PRETRAINED_DIR
    assert pretrained.resolve("xarm_push") == shipped.resolve("xarm_push")


def test_the_shipped_gripper_sweep_reward_pays_for_every_block():
    # The per-block check of the shipped rewards' JSON, on a few seeded episodes: the
    # mean reward by blocks in the band rises by at least 0.1 per block, and stopping
    # after two blocks earns clearly less than finishing (not yet so for every
    # embodiment: docs/experiments.md).
    from graphirl_envs.rebuild_rewards import per_block_rewards
    from reward_models.reward import LearnedReward

    env_id = "GraphIRL/SweepToTop-Gripper-Diverse-v0"
    reward = LearnedReward.load(pretrained.resolve(pretrained.sweep_name("Gripper", "Standard")))
    scores = per_block_rewards(reward, env_id, episodes=3, seed=500)
    means = scores["mean_reward_by_blocks"]
    assert all(count > 0 for count in scores["frames_by_blocks"]), scores
    assert scores["smallest_step"] >= 0.1, means
    assert scores["return_episodes"] >= 2, scores
    assert scores["stop_after_two_return"] < scores["full_expert_return"] - 3.0, scores


def test_per_block_check_pools_frames_by_blocks_and_compares_only_stops_that_ended_at_two():
    import types

    from graphirl_envs.rebuild_rewards import per_block_rewards

    def episode(blocks):
        blocks = np.array(blocks)
        boxes = np.zeros((len(blocks), 5, 4), np.float32)
        boxes[:, 0, 0] = blocks  # the fake reward reads the count from here
        return {"boxes": boxes, "visible": np.ones((len(blocks), 5), bool), "blocks": blocks}

    recorded = {"clean": [episode([0, 1, 2, 3, 3]), episode([0, 1, 2, 3, 3])],
                "noisy": [episode([0, 0, 1, 1, 1])],
                "stop_after_1": [episode([0, 1, 1, 1, 1])],
                # The second stop coasted on to three: not a stop after two.
                "stop_after_2": [episode([0, 1, 2, 2, 2]), episode([0, 1, 2, 3, 3])]}
    reward = types.SimpleNamespace(predict=lambda boxes, visible: boxes[:, 0, 0] - 3.0)
    scores = per_block_rewards(reward, "GraphIRL/SweepToTop-Gripper-Diverse-v0", recorded=recorded)
    assert scores["mean_reward_by_blocks"] == [-3.0, -2.0, -1.0, 0.0]
    assert scores["frames_by_blocks"] == [7, 11, 6, 6]
    assert scores["smallest_step"] == 1.0
    assert scores["return_episodes"] == 1
    assert scores["full_expert_return"] == -3.0 and scores["stop_after_two_return"] == -5.0
    assert scores["stop_after_two_at_least_full"] == 0.0


def test_every_shipped_reward_records_its_recipes_training_settings():
    # One setting for a task's every embodiment and direction, not tuned per embodiment;
    # a JSON without a learning rate predates the field (the paper's 1e-5).
    from graphirl_envs.rebuild_rewards import recipes

    chosen = recipes()
    sweep = {(r.learning_rate, r.iterations) for r in chosen if r.name.startswith("sweep_") and r.model == "interaction"}
    assert len(sweep) == 1
    for recipe in chosen:
        record = json.loads((pretrained.PRETRAINED_DIR / f"{recipe.name}.json").read_text())
        assert (record.get("learning_rate", 1e-5), record["iterations"]) == (recipe.learning_rate, recipe.iterations), \
            recipe.name
