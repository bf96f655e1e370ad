"""The -GraphIRL- ids: each base env with its shipped learned reward, through gym.make,
gym.make_vec (one reward call per step) and SB3's make_vec_env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import graphirl_envs
from graphirl_envs import pretrained
from graphirl_envs.reward_ids import learned_id
from graphirl_envs.wrappers import LearnedGraphReward, LearnedGraphRewardVector

BASE_IDS = [f"GraphIRL/{name}" for name in graphirl_envs.XARM_TASKS] + sorted(graphirl_envs.SWEEP_IDS)
STEPS = 4


def _actions(shape: tuple, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, shape).astype(np.float32)  # every package env: [-1, 1]


def _rewards(env, seed: int, actions) -> list[float]:
    env.reset(seed=seed)
    return [env.step(a)[1] for a in actions]


def test_every_base_env_has_one_learned_reward_id():
    assert sorted(graphirl_envs.LEARNED_REWARD_IDS) == sorted(learned_id(b) for b in BASE_IDS)
    assert len(BASE_IDS) == 11
    assert gym.spec("GraphIRL/SweepToTop-Gripper-Diverse-GraphIRL-v0").kwargs["checkpoint"] == \
        "sweep_gripper_from_standard"
    assert gym.spec("GraphIRL/SweepToTop-Gripper-Standard-GraphIRL-v0").kwargs["checkpoint"] == \
        "sweep_gripper_from_diverse"
    for base_id in BASE_IDS:
        spec, base = gym.spec(learned_id(base_id)), gym.spec(base_id)
        assert spec.max_episode_steps == base.max_episode_steps
        # The shipped reward the wrapper picks for the base env by itself.
        assert spec.kwargs["checkpoint"] == pretrained.default_name(gym.make(base_id).unwrapped)


@pytest.mark.parametrize("base_id", BASE_IDS)
def test_reward_id_is_the_base_env_in_the_wrapper_through_make_and_make_vec(base_id, monkeypatch):
    env_id = learned_id(base_id)
    env = gym.make(env_id, obs_mode="state")
    assert isinstance(env.unwrapped, type(gym.make(base_id).unwrapped))
    (wrapper,) = env.spec.additional_wrappers
    assert wrapper.entry_point == "graphirl_envs.wrappers:LearnedGraphReward"
    assert wrapper.kwargs["checkpoint"] == gym.spec(env_id).kwargs["checkpoint"]
    actions = _actions((STEPS, 2, env.action_space.shape[0]))
    reference = [LearnedGraphReward(gym.make(base_id, obs_mode="state")) for _ in range(2)]
    expected = np.array([_rewards(e, 7 + i, actions[:, i]) for i, e in enumerate(reference)]).T
    assert _rewards(env, 7, actions[:, 0]) == list(expected[:, 0])
    assert _rewards(gym.make(env.spec), 7, actions[:, 0]) == list(expected[:, 0])  # the spec rebuilds it

    envs = gym.make_vec(env_id, num_envs=2, obs_mode="state")
    assert isinstance(envs, LearnedGraphRewardVector)
    calls = []
    predict = type(envs.reward_model).predict

    def spy(self, boxes, mask=None):
        calls.append(len(boxes))
        return predict(self, boxes, mask)

    monkeypatch.setattr(type(envs.reward_model), "predict", spy)  # any reward model of that class counts
    envs.reset(seed=[7, 8])
    rewards, infos = [], []
    for a in actions:
        _, r, _, _, info = envs.step(a)
        rewards.append(r)
        infos.append(info)
    envs.close()
    assert calls == [2] * STEPS, "one batched reward call per vector step"
    np.testing.assert_allclose(rewards, expected, rtol=1e-5)
    np.testing.assert_allclose(infos[-1]["learned_reward"], rewards[-1])
    assert gym.make_vec(envs.spec).num_envs == 2  # the vector spec rebuilds it too


def test_keywords_go_to_the_base_env_and_the_wrapper():
    env = gym.make("GraphIRL/XArmReach-GraphIRL-v0", obs_mode="state", distance="squared", max_episode_steps=3)
    assert env.unwrapped.obs_mode == "state" and env.get_wrapper_attr("reward_model").distance == "squared"
    env.reset(seed=0)
    assert [env.step(env.action_space.sample())[3] for _ in range(3)] == [False, False, True]
    assert gym.make(env.spec).get_wrapper_attr("reward_model").distance == "squared"
    envs = gym.make_vec("GraphIRL/XArmReach-GraphIRL-v0", 2, obs_mode="state", distance="squared",
                        max_episode_steps=3)
    assert envs.reward_model.distance == "squared" and envs.get_attr("obs_mode") == ("state", "state")
    envs.reset(seed=0)
    assert [envs.step(envs.action_space.sample())[3].all() for _ in range(3)] == [False, False, True]
    with pytest.raises(ValueError, match="would make it another env: make that env's -GraphIRL- id instead"):
        gym.make("GraphIRL/SweepToTop-Gripper-Diverse-GraphIRL-v0", embodiment="LongStick")
    with pytest.raises(ValueError, match="would make it another env"):
        gym.make_vec("GraphIRL/SweepToTop-Gripper-Diverse-GraphIRL-v0", 2, variant="Standard")
    with pytest.raises(ValueError, match="vector_mode must be one of"):
        gym.make_vec("GraphIRL/XArmReach-GraphIRL-v0", 2, vector_mode="threads")


def test_async_sub_envs_with_one_reward_call_and_same_step_autoreset():
    envs = gym.make_vec("GraphIRL/XArmReach-GraphIRL-v0", 2, obs_mode="state", vector_mode="async",
                        autoreset_mode="SameStep", max_episode_steps=2)
    try:
        assert isinstance(envs.env, gym.vector.AsyncVectorEnv)
        assert envs.metadata["autoreset_mode"] == envs.autoreset_mode == gym.vector.AutoresetMode.SAME_STEP
        envs.reset(seed=[1, 2])
        envs.step(np.zeros((2, 2), np.float32))
        _, rewards, _, truncated, info = envs.step(np.zeros((2, 2), np.float32))
        assert truncated.all() and "learned_reward" not in info  # reset within the step: rewards in final_info
        np.testing.assert_allclose(info["final_info"]["learned_reward"], rewards)
    finally:
        envs.close()


def test_other_vectorisation_modes_wrap_each_sub_env():
    envs = gym.make_vec("GraphIRL/XArmReach-GraphIRL-v0", 2, vectorization_mode="sync", obs_mode="state")
    assert not isinstance(envs, LearnedGraphRewardVector)
    assert all(isinstance(e, gym.Wrapper) and e.get_wrapper_attr("reward_model") is not None for e in envs.envs)
    envs.reset(seed=0)
    assert "learned_reward" in envs.step(envs.action_space.sample())[4]


def test_sb3_make_vec_env_monitors_the_learned_reward():
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env("GraphIRL/XArmReach-GraphIRL-v0", n_envs=2, env_kwargs={"obs_mode": "state"},
                        wrapper_kwargs=None)
    venv.seed(0)
    venv.reset()
    total = np.zeros(2)
    for _ in range(50):
        _, rewards, dones, infos = venv.step(np.zeros((2, 2), np.float32))
        total += rewards
    assert dones.all()
    # The Monitor make_vec_env adds is outside the learned reward: its returns are the learned ones.
    np.testing.assert_allclose([info["episode"]["r"] for info in infos], total, rtol=1e-4)
    assert all(info["env_reward"] != info["learned_reward"] for info in infos)
