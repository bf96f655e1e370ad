"""GoalConditionedPush: the goal-env layout and the rewards HER recomputes."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import graphirl_envs  # noqa: F401
from graphirl_envs.experts import make_expert
from graphirl_envs.goal_env import GOAL_FREE_STATE, GoalConditionedPush, GoalProjector
from graphirl_envs.wrappers import LearnedGraphReward

PUSH = "GraphIRL/XArmPush-v0"


def _push(learned: bool) -> GoalConditionedPush:
    env = gym.make(PUSH, obs_mode="state")
    return GoalConditionedPush(LearnedGraphReward(env) if learned else env)


def _expert_episode(env: GoalConditionedPush, seed: int, steps: int = 30):
    obs, _ = env.reset(seed=seed)
    expert = make_expert(env)
    achieved, desired, rewards, infos = [], [], [], []
    for _ in range(steps):
        obs, reward, _, _, info = env.step(expert.act())
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        rewards.append(reward)
        infos.append(info)
    return np.array(achieved), np.array(desired), np.array(rewards), infos


def test_observation_splits_the_goal_out_of_the_state():
    env = _push(learned=False)
    obs, _ = env.reset(seed=4)
    task = env.unwrapped
    state = task._state_vector()
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs["observation"], state[GOAL_FREE_STATE])
    np.testing.assert_allclose(obs["achieved_goal"], task.cube_position()[:2], atol=1e-6)
    np.testing.assert_allclose(obs["desired_goal"], task.goal_position()[:2], atol=1e-6)
    goal = task.goal_position()
    # No goal coordinate (nor goal minus cube) is left in the observation.
    assert not np.isin(np.round(goal, 5), np.round(obs["observation"], 5)).any()


@pytest.mark.parametrize("seed", [0, 7, 19])
def test_projected_goal_box_is_the_envs_goal_box(seed):
    env = _push(learned=False)
    _, info = env.reset(seed=seed)
    task = env.unwrapped
    project = GoalProjector(task)
    goal_node = task.node_names.index("goal")
    boxes, visible = project(task.goal_position()[:2])
    np.testing.assert_allclose(boxes[0], info["boxes"][goal_node], atol=1e-6)
    # Goals elsewhere, projected by the same projector, against the env's own box
    # of a goal moved there.
    others = task.goal_position()[:2] + np.array([[0.12, -0.08], [-0.1, 0.15], [0.2, 0.1]])
    boxes, visible = project(others)
    assert visible.all()
    for goal_xy, box in zip(others, boxes):
        task.data.mocap_pos[task._goal_mocap][:2] = goal_xy
        mujoco.mj_forward(task.model, task.data)
        moved, _ = task.node_boxes()
        np.testing.assert_allclose(box, moved[goal_node], atol=1e-6)
    assert np.ptp(boxes[:, 0]) > 0.05  # the boxes did move
    assert visible[0]
    # Anywhere else on the table: moving the mocap and projecting the scene agree too.
    elsewhere = np.array([1.62, 0.18])
    task.data.mocap_pos[task._goal_mocap][:2] = elsewhere
    mujoco.mj_kinematics(task.model, task.data)
    scene_boxes, _ = task.node_boxes()
    np.testing.assert_allclose(GoalProjector(task)(elsewhere)[0][0], scene_boxes[task.node_names.index("goal")], atol=1e-6)


@pytest.mark.parametrize("learned", [False, True])
def test_compute_reward_with_the_real_goal_is_the_step_reward(learned):
    env = _push(learned)
    achieved, desired, rewards, infos = _expert_episode(env, seed=3)
    np.testing.assert_allclose(env.compute_reward(achieved, desired, infos), rewards, atol=1e-5)
    single = env.compute_reward(achieved[-1], desired[-1], infos[-1])
    assert np.ndim(single) == 0 and single == pytest.approx(rewards[-1], abs=1e-5)  # gymnasium's GoalEnv: a scalar


def test_learned_reward_is_found_under_other_wrappers():
    inner = LearnedGraphReward(gym.make(PUSH, obs_mode="state"))
    env = GoalConditionedPush(gym.wrappers.RecordEpisodeStatistics(inner))
    achieved, desired, rewards, infos = _expert_episode(env, seed=2, steps=5)
    np.testing.assert_allclose(env.compute_reward(achieved, desired, infos), rewards, atol=1e-5)
    assert np.any(np.abs(rewards - [i["env_reward"] for i in infos]) > 0.01)  # the learned reward, not the env's


def test_relabelled_goals_pay_for_the_cube_where_it_went():
    env = _push(learned=True)
    achieved, desired, rewards, infos = _expert_episode(env, seed=6, steps=50)
    step = 10  # mid-push: the cube is still far from the real goal
    assert np.linalg.norm(achieved[step] - desired[step]) > 0.1
    relabelled = env.compute_reward(achieved, np.repeat(achieved[step : step + 1], len(achieved), 0), infos)
    assert np.all(np.isfinite(relabelled))
    # With the goal put where the cube is, that frame reads as (nearly) the task done.
    assert relabelled[step] > rewards[step] + 0.2
    # ... and far from where the cube was then, as far from done as at the start.
    elsewhere = env.compute_reward(achieved[step:step + 1], achieved[:1] + [[0.0, 0.3]], infos[step])
    assert elsewhere < relabelled[step] - 0.2


def test_check_env_and_spec_round_trip():
    from gymnasium.utils.env_checker import check_env

    env = _push(learned=True)
    check_env(env, skip_render_check=True)
    rebuilt = gym.make(env.spec)
    assert isinstance(rebuilt, GoalConditionedPush) and rebuilt.get_wrapper_attr("reward_model") is not None
    obs, _ = env.reset(seed=5)
    obs_rebuilt, _ = rebuilt.reset(seed=5)
    for key in obs:
        np.testing.assert_array_equal(obs[key], obs_rebuilt[key])
    action = np.array([0.5, -0.3], dtype=np.float32)
    assert env.step(action)[1] == pytest.approx(rebuilt.step(action)[1])


def test_bad_uses_are_refused():
    with pytest.raises(TypeError, match="XArmPush"):
        GoalConditionedPush(gym.make("GraphIRL/XArmReach-v0", obs_mode="state"))
    with pytest.raises(ValueError, match="obs_mode='state'"):
        GoalConditionedPush(gym.make(PUSH))
    env = _push(learned=True)
    achieved, desired, _, infos = _expert_episode(env, seed=1, steps=2)
    with pytest.raises(KeyError, match="copy_info_dict"):
        env.compute_reward(achieved, desired, [{}, {}])
    with pytest.raises(ValueError, match="2 goals but 1 info"):
        env.compute_reward(achieved, desired, infos[:1])
    # The learned reward around a vector of goal envs: HER would relabel with the env's reward.
    from stable_baselines3.common.vec_env import DummyVecEnv

    from graphirl_envs.sb3 import VecLearnedGraphReward

    with pytest.raises(ValueError, match=r"goal envs with their own compute_reward .*GoalConditionedPush\(Learned"):
        VecLearnedGraphReward(DummyVecEnv([lambda: _push(learned=False)]))


def test_sac_her_smoke_run(tmp_path):
    out = tmp_path / "her"
    result = subprocess.run(
        [sys.executable, "-m", "graphirl_envs.train_sac", "--env-id", PUSH, "--her", "--total-steps", "400",
         "--n-envs", "2", "--learning-starts", "100", "--eval-every", "400", "--eval-episodes", "2",
         "--video-episodes", "0", "--no-progress", "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["config"]["her"] is True
    assert [r["steps"] for r in metrics["evaluations"]] == [0, 400]
    assert all(np.isfinite(r["return"]) for r in metrics["evaluations"])
    from graphirl_envs.train_sac import SavedPolicy

    env = GoalConditionedPush(gym.make(PUSH, obs_mode="state"))
    with pytest.raises(ValueError, match="a --her run's actor"):
        SavedPolicy(out / "policy.safetensors", env.action_space)


def test_her_refuses_n_step_returns():
    from graphirl_envs.train_sac import SACArgs, train

    with pytest.raises(ValueError, match="n_steps=1"):
        train(SACArgs(env_id=PUSH, her=True, n_steps=3, total_steps=10))
