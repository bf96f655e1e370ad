"""The goal envs (gymnasium-robotics' GoalEnv) and GoalConditionedPush: the goal layout,
the rewards HER recomputes, and HER training on each goal env."""

from __future__ import annotations

import json
import pickle

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium_robotics.core import GoalEnv

import graphirl_envs
from graphirl_envs.experts import make_expert
from graphirl_envs.xarm.goal import GOAL_FREE_STATE, GoalConditionedPush, GoalProjector, XArmGoalEnv
from graphirl_envs.wrappers import LearnedGraphReward

PUSH = "GraphIRL/XArmPush-v0"
GOAL_IDS = list(graphirl_envs.XARM_GOAL_IDS.values())
GOAL_SHAPES = {"GraphIRL/XArmReachGoal-v0": (6, 2), "GraphIRL/XArmPushGoal-v0": (22, 2),
               "GraphIRL/XArmPegInBoxGoal-v0": (9, 3)}


def _goal_env(env_id: str, learned: bool) -> gym.Env:
    env = gym.make(env_id)
    return LearnedGraphReward(env) if learned else env


def _compute(env: gym.Env, name: str):
    """What HER calls: the method as the wrapper stack gives it."""
    return env.get_wrapper_attr(name)


def _random_goal(env_id: str, task, rng: np.random.Generator) -> np.ndarray:
    """A goal on the table in reach of the arm (PegInBox: the box's floor, up to 10 cm above its place)."""
    goal = task.goal_position().copy()
    goal[:2] = [rng.uniform(1.45, 1.72), rng.uniform(0.12, 0.48)]
    if "PegInBox" in env_id:
        goal[2] += rng.uniform(0.0, 0.1)
    return goal


def _move_goal(task, goal: np.ndarray) -> None:
    task.goal_position()[:] = goal  # the goal's mocap position, in place
    mujoco.mj_forward(task.model, task.data)


def _actions(env_id: str, rng: np.random.Generator, steps: int) -> np.ndarray:
    actions = rng.uniform(-1, 1, size=(steps, 3 if "PegInBox" in env_id else 2)).astype(np.float32)
    if "PegInBox" in env_id:
        actions[:, 2] = 1.0  # the peg stays above the box's walls, so a moved box changes no contact
    return actions


@pytest.mark.parametrize("env_id", GOAL_IDS)
def test_goal_ids_are_gymnasium_robotics_goal_envs(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id)
    assert isinstance(env.unwrapped, GoalEnv) and isinstance(env.unwrapped, XArmGoalEnv)
    observation, goal = GOAL_SHAPES[env_id]
    space = env.observation_space
    assert space["observation"].shape == (observation,)
    assert space["achieved_goal"].shape == space["desired_goal"].shape == (goal,)
    obs, _ = env.reset(seed=3)
    assert space.contains(obs)
    task = env.unwrapped
    np.testing.assert_allclose(obs["desired_goal"], task.goal_position()[:goal], atol=1e-6)
    state = task._state_vector()
    # No goal coordinate is left in the observation.
    assert not np.isin(np.round(task.goal_position(), 5), np.round(obs["observation"], 5)).any()
    assert np.isin(np.round(obs["observation"], 6), np.round(state, 6)).all()
    assert env.spec.max_episode_steps == 50
    check_env(env.unwrapped, skip_render_check=True)
    copy = pickle.loads(pickle.dumps(env))  # async vector envs and SubprocVecEnv send envs to workers
    for key, value in copy.reset(seed=3)[0].items():
        np.testing.assert_array_equal(value, obs[key])
    with pytest.raises(ValueError, match="obs_mode='state'"):
        gym.make(env_id, obs_mode="multiview")


@pytest.mark.parametrize("env_id", GOAL_IDS)
@pytest.mark.parametrize("learned", [False, True], ids=["env_reward", "learned_reward"])
def test_compute_functions_are_the_step_results_for_random_goals(env_id, learned):
    """Twin episodes, same seed and actions: one with the env's goal (A), one with the
    goal moved to a random place (B). B's step results are what A's transitions,
    relabelled to B's goal, must be given by compute_reward/terminated/truncated."""
    rng = np.random.default_rng(len(env_id) + learned)
    steps = 12
    for trial in range(2):
        env_a, env_b = _goal_env(env_id, learned), _goal_env(env_id, learned)
        seed = int(rng.integers(1000))
        env_a.reset(seed=seed)
        env_b.reset(seed=seed)
        goal = _random_goal(env_id, env_b.unwrapped, rng)
        _move_goal(env_a.unwrapped, env_a.unwrapped.goal_position().copy())
        _move_goal(env_b.unwrapped, goal)
        dims = env_a.observation_space["desired_goal"].shape[0]
        a, b = {"achieved": [], "info": []}, {"achieved": [], "desired": [], "reward": [], "info": [], "ends": []}
        for action in _actions(env_id, rng, steps):
            obs_a, _, _, _, info_a = env_a.step(action)
            obs_b, reward_b, terminated, truncated, info_b = env_b.step(action)
            a["achieved"].append(obs_a["achieved_goal"])
            a["info"].append(info_a)
            for key, value in (("achieved", obs_b["achieved_goal"]), ("desired", obs_b["desired_goal"]),
                               ("reward", reward_b), ("info", info_b), ("ends", (terminated, truncated))):
                b[key].append(value)
            # One transition: B's own goals.
            single = _compute(env_b, "compute_reward")(obs_b["achieved_goal"], obs_b["desired_goal"], info_b)
            assert isinstance(single, float)
            if learned:
                assert single == pytest.approx(reward_b, abs=1e-5)
            else:
                assert single == reward_b  # the step reward is computed so
            assert _compute(env_b, "compute_terminated")(obs_b["achieved_goal"], obs_b["desired_goal"], info_b) \
                is terminated is False
            assert _compute(env_b, "compute_truncated")(obs_b["achieved_goal"], obs_b["desired_goal"], info_b) \
                is truncated is False
        np.testing.assert_allclose(b["desired"], np.repeat(goal[None, :dims], steps, 0), atol=1e-6)
        np.testing.assert_allclose(a["achieved"], b["achieved"], atol=1e-9)  # the moved goal changed nothing else
        # A batch: A's transitions relabelled to B's goal.
        achieved, desired = np.array(a["achieved"]), np.array(b["desired"])
        rewards = _compute(env_a, "compute_reward")(achieved, desired, a["info"])
        assert rewards.shape == (steps,)
        np.testing.assert_allclose(rewards, b["reward"], atol=1e-5 if learned else 1e-7)
        for name, column in (("compute_terminated", 0), ("compute_truncated", 1)):
            ends = _compute(env_a, name)(achieved, desired, a["info"])
            assert ends.dtype == bool and ends.shape == (steps,)
            np.testing.assert_array_equal(ends, [e[column] for e in b["ends"]])
        # B's own transitions as a batch, against the same ones one by one.
        batch = _compute(env_b, "compute_reward")(np.array(b["achieved"]), desired, b["info"])
        singles = [_compute(env_b, "compute_reward")(x, y, i) for x, y, i in zip(b["achieved"], desired, b["info"])]
        np.testing.assert_allclose(batch, singles, atol=1e-6 if learned else 0)
        # The learned reward is the one relabelled, not the env's.
        if learned:
            env_rewards = [i["env_reward"] for i in b["info"]]
            assert np.max(np.abs(np.array(b["reward"]) - env_rewards)) > 0.05


@pytest.mark.parametrize("env_id", GOAL_IDS)
def test_projected_goal_boxes_are_the_envs_in_every_graph_camera(env_id):
    env = gym.make(env_id)
    _, info = env.reset(seed=11)
    task = env.unwrapped
    project = GoalProjector(task)
    assert len(project.node_indices) == len(task.graph_cameras)  # PegInBox: box and box@side
    dims = project.goal_dims
    boxes, visible = project(task.goal_position()[:dims])
    np.testing.assert_allclose(boxes[0], info["boxes"][project.node_indices], atol=1e-6)
    rng = np.random.default_rng(0)
    goals = [_random_goal(env_id, task, rng) for _ in range(4)]
    boxes, visible = project(np.array(goals)[:, :dims])
    assert visible.all()
    for goal, box in zip(goals, boxes):
        _move_goal(task, goal)
        moved, _ = task.node_boxes()
        np.testing.assert_allclose(box, moved[project.node_indices], atol=1e-6)
    assert np.ptp(boxes[:, 0, 0]) > 0.05  # the boxes did move


@pytest.mark.parametrize("env_id", GOAL_IDS)
def test_her_relabels_with_the_learned_reward_through_sb3s_env_method(env_id):
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: LearnedGraphReward(gym.make(env_id))])
    env = venv.envs[0]
    obs, _ = env.reset(seed=1)
    expert = make_expert(env)
    transitions = [env.step(expert.act()) for _ in range(8)]
    achieved = np.array([t[0]["achieved_goal"] for t in transitions])
    infos = [t[4] for t in transitions]
    # Relabelled to where the object went last: as HER's "future" strategy does.
    future = np.repeat(achieved[-1:], len(achieved), 0)
    (learned,) = venv.env_method("compute_reward", achieved, future, infos, indices=[0])
    own = env.unwrapped.compute_reward(achieved, future, infos)
    assert learned.shape == own.shape == (8,)
    assert learned[-1] > np.median(learned)  # the last frame, with the goal put at its object, pays most
    assert np.max(np.abs(learned - own)) > 0.05  # the learned reward, not the env's
    # Plain envs have no compute_reward, learned or not.
    assert not hasattr(LearnedGraphReward(gym.make(env_id.replace("Goal", ""), obs_mode="state")), "compute_reward")


def test_bad_calls_are_refused():
    env = _goal_env("GraphIRL/XArmPegInBoxGoal-v0", learned=True)
    obs, info = env.reset(seed=0)
    obs, _, _, _, info = env.step(env.action_space.sample())
    compute = _compute(env, "compute_reward")
    with pytest.raises(ValueError, match=r"desired_goal must have shape \(3,\) or \(B, 3\), got \(2,\)"):
        compute(obs["achieved_goal"], obs["desired_goal"][:2], info)
    with pytest.raises(ValueError, match="2 goals but 1 info"):
        compute(np.stack([obs["achieved_goal"]] * 2), np.stack([obs["desired_goal"]] * 2), [info])
    with pytest.raises(KeyError, match="copy_info_dict"):
        compute(obs["achieved_goal"], obs["desired_goal"], {})
    with pytest.raises(ValueError, match="3 achieved goals but 2 desired"):
        _compute(env, "compute_terminated")(np.zeros((3, 3)), np.zeros((2, 3)), [info] * 3)


# ------------------------------------------------ GoalConditionedPush (the wrapper before the ids)
def _push(learned: bool) -> GoalConditionedPush:
    env = gym.make(PUSH, obs_mode="state")
    return GoalConditionedPush(LearnedGraphReward(env) if learned else env)


def _expert_episode(env, seed: int, steps: int = 30):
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


def test_goal_conditioned_push_is_the_push_goal_env():
    wrapped = _push(learned=True)
    goal_env = LearnedGraphReward(gym.make("GraphIRL/XArmPushGoal-v0"))
    assert wrapped.observation_space == goal_env.observation_space
    old = _expert_episode(wrapped, seed=3)
    new = _expert_episode(goal_env, seed=3)
    for x, y in zip(old[:3], new[:3]):
        np.testing.assert_allclose(x, y, atol=1e-6)
    np.testing.assert_allclose(wrapped.compute_reward(*old[:2], old[3]), _compute(goal_env, "compute_reward")(
        *new[:2], new[3]), atol=1e-6)
    obs, _ = wrapped.reset(seed=4)
    np.testing.assert_array_equal(obs["observation"], wrapped.unwrapped._state_vector()[GOAL_FREE_STATE])


@pytest.mark.parametrize("learned", [False, True])
def test_goal_conditioned_push_compute_reward_is_the_step_reward(learned):
    env = _push(learned)
    achieved, desired, rewards, infos = _expert_episode(env, seed=3)
    np.testing.assert_allclose(env.compute_reward(achieved, desired, infos), rewards, atol=1e-5)
    single = env.compute_reward(achieved[-1], desired[-1], infos[-1])
    assert np.ndim(single) == 0 and single == pytest.approx(rewards[-1], abs=1e-5)
    assert env.compute_terminated(achieved[-1], desired[-1], infos[-1]) is False
    assert not env.compute_truncated(achieved, desired, infos).any()


def test_goal_conditioned_push_finds_the_learned_reward_under_other_wrappers_and_round_trips():
    inner = LearnedGraphReward(gym.make(PUSH, obs_mode="state"))
    env = GoalConditionedPush(gym.wrappers.RecordEpisodeStatistics(inner))
    achieved, desired, rewards, infos = _expert_episode(env, seed=2, steps=5)
    np.testing.assert_allclose(env.compute_reward(achieved, desired, infos), rewards, atol=1e-5)
    assert np.any(np.abs(rewards - [i["env_reward"] for i in infos]) > 0.01)  # the learned reward, not the env's
    rebuilt = gym.make(_push(learned=True).spec)
    assert isinstance(rebuilt, GoalConditionedPush) and rebuilt.get_wrapper_attr("reward_model") is not None


def test_goal_conditioned_push_refuses_other_envs():
    with pytest.raises(TypeError, match="XArmPush"):
        GoalConditionedPush(gym.make("GraphIRL/XArmReach-v0", obs_mode="state"))
    with pytest.raises(TypeError, match="XArmPush"):
        GoalConditionedPush(gym.make("GraphIRL/XArmPushGoal-v0"))  # already a goal env
    with pytest.raises(ValueError, match="obs_mode='state'"):
        GoalConditionedPush(gym.make(PUSH))
    # The learned reward around a vector of goal envs: HER would relabel with the env's reward.
    from stable_baselines3.common.vec_env import DummyVecEnv

    from graphirl_envs.sb3 import VecLearnedGraphReward

    with pytest.raises(ValueError, match=r"goal envs with their own compute_reward .*LearnedGraphReward\(gym.make"):
        VecLearnedGraphReward(DummyVecEnv([lambda: gym.make("GraphIRL/XArmReachGoal-v0")]))


# ------------------------------------------------------------------------- HER training
@pytest.mark.parametrize("env_id", ["GraphIRL/XArmReach-v0", "GraphIRL/XArmPushGoal-v0",
                                    "GraphIRL/XArmPegInBoxGoal-v0"])
def test_sac_her_smoke_run(env_id, tmp_path):
    from graphirl_envs.rl import SACArgs, SavedPolicy, train

    out = tmp_path / "her"
    args = SACArgs(env_id=env_id, her=True, total_steps=200, n_envs=2, learning_starts=100, batch_size=32,
                   net_arch=(32, 32), eval_every=200, eval_episodes=1, video_episodes=0, progress=False, out=out)
    result = train(args)
    assert result["config"]["her"] is True
    assert [r["steps"] for r in result["evaluations"]] == [0, 200]
    assert all(np.isfinite(r["return"]) for r in result["evaluations"])
    assert json.loads((out / "metrics.json").read_text())["config"]["env_id"] == env_id
    with pytest.raises(ValueError, match="a --her run's actor"):
        SavedPolicy(out / "policy.safetensors", gym.make(env_id.replace("Goal", ""), obs_mode="state").action_space)


def test_her_arguments_are_checked():
    from graphirl_envs.rl import SACArgs, check_args

    with pytest.raises(ValueError, match="n_steps=1"):
        check_args(SACArgs(env_id=PUSH, her=True, n_steps=3, total_steps=10))
    with pytest.raises(ValueError, match="her needs an xArm task"):
        check_args(SACArgs(env_id="GraphIRL/SweepToTop-Gripper-Standard-v0", her=True))
    with pytest.raises(ValueError, match="is a goal env .*add --her"):
        check_args(SACArgs(env_id="GraphIRL/XArmPushGoal-v0"))
