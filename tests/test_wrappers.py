"""LearnedGraphReward: reward replaced, env reward kept, mismatch rejected, specs, vectors."""

from __future__ import annotations

import dataclasses
import functools
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import graphirl_envs
from graphirl_envs.wrappers import LearnedGraphReward, LearnedGraphRewardVector, RewardMismatchError
from reward_models.checkpoint import RewardCheckpoint, save_checkpoint
from reward_models.models import build_encoder
from reward_models.reward import LearnedReward

REACH = "GraphIRL/XArmReach-v0"


def fake_checkpoint(path, node_names, seed=0):
    torch.manual_seed(seed)
    encoder = build_encoder("interaction", num_nodes=len(node_names), hidden_size=32, embedding_size=16)
    goal = torch.randn(16)
    return save_checkpoint(path, RewardCheckpoint(encoder, goal, {"l2": 2.0, "squared": 4.0}, tuple(node_names)))


class FakeBoxEnv(gym.Env):
    """Two nodes sliding along x; the env's own reward is always 1."""

    metadata = {"render_modes": []}

    def __init__(self):
        self.node_names = ("gripper", "goal")
        self.observation_space = spaces.Box(-1.0, 2.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.x = 0.0

    def _info(self):
        boxes = np.array([[self.x, 0.4, self.x + 0.1, 0.5], [0.8, 0.4, 0.9, 0.5]], np.float32)
        return {"boxes": boxes, "boxes_visible": np.array([True, self.x < 0.5])}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = 0.1
        return np.array([self.x], np.float32), self._info()

    def step(self, action):
        self.x = float(np.clip(self.x + 0.05 * float(action[0]), 0.0, 0.9))
        return np.array([self.x], np.float32), 1.0, False, False, self._info()


@pytest.fixture(scope="module")
def reach_checkpoint(tmp_path_factory):
    return fake_checkpoint(tmp_path_factory.mktemp("ckpt") / "reach.safetensors", ("gripper", "goal"))


def test_reward_replaced_and_env_reward_kept(reach_checkpoint):
    env = LearnedGraphReward(FakeBoxEnv(), checkpoint=str(reach_checkpoint))
    reference = LearnedReward.load(reach_checkpoint)
    env.reset(seed=0)
    for _ in range(12):  # the goal becomes masked half way: the mask reaches the model
        _, reward, _, _, info = env.step(np.array([1.0], np.float32))
        expected = reference.predict(info["boxes"][None], info["boxes_visible"][None])[0]
        assert isinstance(reward, float) and np.isfinite(reward)
        assert reward == pytest.approx(float(expected), rel=1e-6)
        assert info["env_reward"] == 1.0 and info["learned_reward"] == reward
        assert reward != 1.0


def test_distance_argument_switches_the_form(reach_checkpoint):
    l2 = LearnedGraphReward(FakeBoxEnv(), checkpoint=str(reach_checkpoint), distance="l2")
    sq = LearnedGraphReward(FakeBoxEnv(), checkpoint=str(reach_checkpoint), distance="squared")
    l2.reset(seed=0)
    sq.reset(seed=0)
    a = l2.step(np.zeros(1, np.float32))[1]
    b = sq.step(np.zeros(1, np.float32))[1]
    assert b == pytest.approx(-(a * 2.0) ** 2 / 4.0, rel=1e-5)


def test_mismatched_checkpoint_is_rejected_with_the_difference(tmp_path):
    push = fake_checkpoint(tmp_path / "push.safetensors", ("gripper", "cube", "goal"))
    with pytest.raises(RewardMismatchError, match=r"\['gripper', 'cube', 'goal'\].*\['gripper', 'goal'\]"):
        LearnedGraphReward(FakeBoxEnv(), checkpoint=str(push))
    swapped = fake_checkpoint(tmp_path / "swapped.safetensors", ("goal", "gripper"))
    with pytest.raises(RewardMismatchError, match="different order"):
        LearnedGraphReward(FakeBoxEnv(), checkpoint=str(swapped))
    # The shipped two-view PegInBox reward on the paper's one-view graph: the message says how to fix it.
    one_view = gym.make("GraphIRL/XArmPegInBox-v0", obs_mode="state", graph_cameras=["third_person"])
    with pytest.raises(RewardMismatchError, match=r"'peg@side', 'box@side'\] but .*\['peg', 'box'\].*graph_cameras"):
        LearnedGraphReward(one_view)
    # A reward of the third-person view does not fit another view's boxes: their nodes
    # are named for their camera.
    third_person = fake_checkpoint(tmp_path / "peg_third_person.safetensors", ("peg", "box"))
    LearnedGraphReward(one_view, checkpoint=str(third_person))
    side_only = gym.make("GraphIRL/XArmPegInBox-v0", obs_mode="state", graph_cameras=["side"])
    assert side_only.unwrapped.node_names == ("peg@side", "box@side")
    with pytest.raises(RewardMismatchError, match=r"\['peg@side', 'box@side'\]"):
        LearnedGraphReward(side_only, checkpoint=str(third_person))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        LearnedGraphReward(FakeBoxEnv(), checkpoint=str(tmp_path / "nope.safetensors"))
    for directory in (str(tmp_path), "", "."):
        with pytest.raises(IsADirectoryError, match="is a directory, not a checkpoint file"):
            LearnedGraphReward(FakeBoxEnv(), checkpoint=directory)
    with pytest.raises(FileNotFoundError, match="no shipped reward named 'nope'"):
        LearnedGraphReward(FakeBoxEnv(), checkpoint="nope")


@pytest.mark.parametrize("obs_mode", ["state", "multiview"])
def test_check_env_on_wrapped_env(reach_checkpoint, obs_mode):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = LearnedGraphReward(gym.make(REACH, obs_mode=obs_mode), checkpoint=str(reach_checkpoint))
    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=False)


def test_spec_round_trip_and_additional_wrappers(reach_checkpoint):
    env = LearnedGraphReward(gym.make(REACH, obs_mode="state"), checkpoint=str(reach_checkpoint))
    rebuilt = gym.make(env.spec)
    assert isinstance(rebuilt, LearnedGraphReward)
    assert rebuilt.spec.additional_wrappers[-1].kwargs["checkpoint"] == str(reach_checkpoint)
    # gymnasium takes extra wrappers through an env spec: a registered id or a copy of one.
    wrapper = LearnedGraphReward.wrapper_spec(checkpoint=str(reach_checkpoint))
    spec = dataclasses.replace(gym.spec(REACH), kwargs={"obs_mode": "state"}, additional_wrappers=(wrapper,))
    made = gym.make(spec)
    assert isinstance(made, LearnedGraphReward)
    actions = np.random.default_rng(0).uniform(-1, 1, (10, 2)).astype(np.float32)
    rewards = []
    for e in (env, rebuilt, made):
        e.reset(seed=3)
        rewards.append([e.step(a)[1] for a in actions])
    assert rewards[0] == rewards[1] == rewards[2]


def _single_env_rewards(checkpoint, seeds, actions):
    out = []
    for i, seed in enumerate(seeds):
        env = LearnedGraphReward(gym.make(REACH, obs_mode="state"), checkpoint=str(checkpoint))
        env.reset(seed=seed)
        out.append([env.step(a[i])[1] for a in actions])
    return np.array(out).T  # (steps, envs)


def _count_predict_calls(reward_model):
    calls = []
    original = reward_model.predict

    def counted(boxes, mask=None):
        calls.append(len(boxes))
        return original(boxes, mask)

    reward_model.predict = counted
    return calls


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_gymnasium_vector_env_matches_single_envs_with_one_call_per_step(reach_checkpoint, mode):
    seeds, steps = [11, 12, 13], 20
    actions = np.random.default_rng(1).uniform(-1, 1, (steps, 3, 2)).astype(np.float32)
    vec = LearnedGraphRewardVector(gym.make_vec(REACH, num_envs=3, vectorization_mode=mode, obs_mode="state"),
                                   checkpoint=str(reach_checkpoint))
    calls = _count_predict_calls(vec.reward_model)
    vec.reset(seed=seeds)
    rewards = np.array([vec.step(a)[1] for a in actions])
    vec.close()
    np.testing.assert_allclose(rewards, _single_env_rewards(reach_checkpoint, seeds, actions), rtol=1e-5)
    assert calls == [3] * steps


def test_gymnasium_vector_env_zero_reward_on_autoreset_step(reach_checkpoint):
    vec = LearnedGraphRewardVector(gym.make_vec(REACH, num_envs=2, obs_mode="state"), checkpoint=str(reach_checkpoint))
    vec.reset(seed=0)
    for t in range(51):
        _, rewards, _, truncated, _ = vec.step(np.zeros((2, 2), np.float32))
        if t == 49:
            assert truncated.all()
    assert (rewards == 0.0).all()  # step 51 is the autoreset step


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_same_step_autoreset_scores_the_final_frame_not_the_next_episode(reach_checkpoint, mode):
    seeds, steps = [5, 6], 50
    actions = np.random.default_rng(3).uniform(-1, 1, (steps, 2, 2)).astype(np.float32)
    vec = LearnedGraphRewardVector(
        gym.make_vec(REACH, num_envs=2, vectorization_mode=mode, obs_mode="state",
                     vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}),
        checkpoint=str(reach_checkpoint))
    vec.reset(seed=seeds)
    rewards = []
    for a in actions:
        _, r, _, truncated, _ = vec.step(a)
        rewards.append(r)
    vec.close()
    assert truncated.all()  # the last step ended both episodes and reset them at once
    np.testing.assert_allclose(np.array(rewards), _single_env_rewards(reach_checkpoint, seeds, actions), rtol=1e-5)


def test_same_step_autoreset_info_has_the_rewards_where_wrapped_sub_envs_put_them(reach_checkpoint):
    """Both routes give the ended step's rewards in final_info, with their masks."""
    actions = np.zeros((3, 2, 2), np.float32)
    make = functools.partial(gym.make_vec, REACH, num_envs=2, obs_mode="state", max_episode_steps=3,
                             vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})
    routes = [LearnedGraphRewardVector(make(), checkpoint=str(reach_checkpoint)),
              make(wrappers=[functools.partial(LearnedGraphReward, checkpoint=str(reach_checkpoint))])]
    finals = []
    for vec in routes:
        vec.reset(seed=[5, 6])
        for a in actions:
            _, rewards, _, truncated, info = vec.step(a)
        assert truncated.all() and info["_final_info"].all()
        final = info["final_info"]
        assert final["_learned_reward"].all() and final["_env_reward"].all()
        np.testing.assert_allclose(final["learned_reward"], rewards, rtol=1e-6)
        finals.append((final["learned_reward"], final["env_reward"]))
        vec.close()
    np.testing.assert_allclose(finals[0], finals[1], rtol=1e-5)


@pytest.mark.parametrize("autoreset_mode", [gym.vector.AutoresetMode.NEXT_STEP, gym.vector.AutoresetMode.SAME_STEP])
def test_a_step_that_resets_every_sub_env_has_the_reward_entries_of_sub_envs_wrapped_one_by_one(reach_checkpoint,
                                                                                                autoreset_mode):
    """Where no sub-env has a reward (each only reset), neither route adds its entries."""
    make = functools.partial(gym.make_vec, REACH, num_envs=2, obs_mode="state", max_episode_steps=3,
                             vector_kwargs={"autoreset_mode": autoreset_mode})
    routes = [LearnedGraphRewardVector(make(), checkpoint=str(reach_checkpoint)),
              make(wrappers=[functools.partial(LearnedGraphReward, checkpoint=str(reach_checkpoint))])]
    entries = ["_env_reward", "_learned_reward", "env_reward", "learned_reward"]
    keys = []
    for vec in routes:
        vec.reset(seed=[5, 6])
        steps = []
        for _ in range(5):
            info = vec.step(np.zeros((2, 2), np.float32))[4]
            steps.append([sorted(k for k in where if k in entries) for where in (info, info.get("final_info", {}))])
        keys.append(steps)
        vec.close()
    assert keys[0] == keys[1]
    # NEXT_STEP: the 4th step only resets both; SAME_STEP: the 3rd ends and resets both within the step.
    only_reset = 3 if autoreset_mode == gym.vector.AutoresetMode.NEXT_STEP else 2
    assert keys[0][only_reset][0] == [] and keys[0][0] == [entries, []]
    if autoreset_mode == gym.vector.AutoresetMode.SAME_STEP:
        assert keys[0][only_reset][1] == entries


@pytest.mark.filterwarnings("ignore:LearnedGraphReward wraps a")
def test_the_learned_reward_is_applied_once(reach_checkpoint):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from graphirl_envs.sb3 import VecLearnedGraphReward

    checkpoint = str(reach_checkpoint)
    once = LearnedGraphReward(gym.make(REACH, obs_mode="state"), checkpoint=checkpoint)
    with pytest.raises(ValueError, match="already has a LearnedGraphReward inside"):
        LearnedGraphReward(gym.wrappers.RecordEpisodeStatistics(once), checkpoint=checkpoint)
    with pytest.raises(ValueError, match="sub-envs already have a LearnedGraphReward"):
        LearnedGraphRewardVector(gym.make_vec(REACH, 2, obs_mode="state", wrappers=[LearnedGraphReward]))
    hidden = LearnedGraphRewardVector(gym.make_vec(REACH, 2, obs_mode="state", wrappers=[
        lambda env: LearnedGraphReward(env, checkpoint=checkpoint)]), checkpoint=checkpoint)
    hidden.reset(seed=0)
    with pytest.raises(ValueError, match="sub-envs already have a LearnedGraphReward"):  # seen at the first step
        hidden.step(np.zeros((2, 2), np.float32))
    venv = make_vec_env(REACH, n_envs=2, env_kwargs={"obs_mode": "state"})
    for inner, message in [(VecNormalize(venv), r"VecNormalize\(norm_reward=True\) inside"),
                           (VecLearnedGraphReward(venv, checkpoint=checkpoint), "already has a VecLearnedGraphReward"),
                           (make_vec_env(REACH, n_envs=2, env_kwargs={"obs_mode": "state"},
                                         wrapper_class=lambda env: LearnedGraphReward(env, checkpoint=checkpoint)),
                            "sub-envs already have a LearnedGraphReward")]:
        with pytest.raises(ValueError, match=message):
            VecLearnedGraphReward(inner, checkpoint=checkpoint)
    VecLearnedGraphReward(VecNormalize(venv, norm_reward=False), checkpoint=checkpoint)  # observations only: fine


@pytest.mark.filterwarnings("ignore:The environment is already wrapped with a `Monitor`")
def test_episode_statistics_inside_the_learned_reward_are_warned_of(reach_checkpoint):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecMonitor

    from graphirl_envs.sb3 import VecLearnedGraphReward

    checkpoint = str(reach_checkpoint)
    with pytest.warns(UserWarning, match="wraps a RecordEpisodeStatistics, whose episode returns are the env's own"):
        LearnedGraphReward(gym.wrappers.RecordEpisodeStatistics(gym.make(REACH, obs_mode="state")),
                           checkpoint=checkpoint)
    with pytest.warns(UserWarning, match="wraps a Monitor"):  # make_vec_env's, under wrapper_class
        make_vec_env(REACH, n_envs=1, env_kwargs={"obs_mode": "state"},
                     wrapper_class=lambda env: LearnedGraphReward(env, checkpoint=checkpoint))
    with pytest.warns(UserWarning, match="wraps a VecMonitor, which records the env's own returns"):
        VecLearnedGraphReward(VecMonitor(make_vec_env(REACH, n_envs=1, env_kwargs={"obs_mode": "state"})),
                              checkpoint=checkpoint)


def test_vector_wrapper_forwards_call_get_attr_and_set_attr(reach_checkpoint):
    vec = LearnedGraphRewardVector(gym.make_vec(REACH, 2, obs_mode="state"), checkpoint=str(reach_checkpoint))
    assert vec.get_attr("node_names") == (("gripper", "goal"), ("gripper", "goal"))
    vec.set_attr("marker", [1, 2])
    assert vec.get_attr("marker") == (1, 2)
    vec.reset(seed=[1, 2])
    distances = vec.call("goal_distance")
    assert len(distances) == 2 and distances[0] != distances[1]
    vec.close()


def test_partial_reset_keeps_the_other_sub_envs_pending_autoreset(reach_checkpoint):
    vec = LearnedGraphRewardVector(gym.make_vec(REACH, num_envs=2, obs_mode="state"), checkpoint=str(reach_checkpoint))
    vec.reset(seed=0)
    for _ in range(50):
        vec.step(np.zeros((2, 2), np.float32))
    vec.reset(options={"reset_mask": np.array([True, False])})
    _, rewards, _, _, info = vec.step(np.zeros((2, 2), np.float32))
    assert rewards[0] != 0.0 and rewards[1] == 0.0  # sub-env 1 is autoresetting this step
    assert info["env_reward"][1] == 0.0


def test_a_failed_partial_reset_leaves_the_autoreset_bookkeeping_as_it_was(reach_checkpoint):
    vec = LearnedGraphRewardVector(gym.make_vec(REACH, num_envs=2, obs_mode="state"), checkpoint=str(reach_checkpoint))
    vec.reset(seed=0)
    for _ in range(50):
        vec.step(np.zeros((2, 2), np.float32))
    with pytest.raises((TypeError, ValueError)):
        vec.reset(options={"reset_mask": np.array([1, 0])})  # gymnasium wants a boolean mask
    _, rewards, _, _, info = vec.step(np.zeros((2, 2), np.float32))
    # Both still autoresetting: zero rewards and, as for sub-envs wrapped one by one, no reward entries.
    assert (rewards == 0.0).all() and "env_reward" not in info and "learned_reward" not in info


def test_vector_info_carries_both_rewards_and_the_distance_is_honoured(reach_checkpoint):
    vec = LearnedGraphRewardVector(gym.make_vec(REACH, num_envs=2, obs_mode="state"), checkpoint=str(reach_checkpoint),
                                   distance="squared")
    single = LearnedGraphReward(gym.make(REACH, obs_mode="state"), checkpoint=str(reach_checkpoint),
                                distance="squared")
    vec.reset(seed=[4, 5])
    single.reset(seed=4)
    action = np.array([[0.5, -0.5], [0.2, 0.1]], np.float32)
    _, rewards, _, _, info = vec.step(action)
    _, single_reward, _, _, single_info = single.step(action[0])
    np.testing.assert_allclose(info["learned_reward"], rewards)
    np.testing.assert_allclose(info["env_reward"], -info["goal_distance"] ** 2, rtol=1e-6)
    for key in ("env_reward", "learned_reward"):  # gymnasium's vector-info masks
        assert info[f"_{key}"].dtype == bool and info[f"_{key}"].tolist() == [True, True]
    assert rewards[0] == pytest.approx(single_reward, rel=1e-5)
    assert single_info["env_reward"] == pytest.approx(info["env_reward"][0])
    vec.close()


class StaggeredBoxEnv(FakeBoxEnv):
    """FakeBoxEnv whose episodes end after 3, 4 or 5 steps (seed % 3), so sub-envs of a
    vector env end on different steps."""

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.length = 3 + seed % 3
        self.t = 0
        return super().reset(seed=seed, options=options)

    def step(self, action):
        self.t += 1
        obs, reward, _, _, info = super().step(action)
        return obs, reward, self.t >= self.length, False, info


gym.register("GraphIRLTest/Staggered-v0", entry_point=StaggeredBoxEnv)


def _staggered_reference(checkpoint, seeds, actions, same_step: bool) -> np.ndarray:
    """Rewards of single wrapped envs, reset as a vector env in each autoreset mode resets them."""
    out = []
    for i, seed in enumerate(seeds):
        env = LearnedGraphReward(StaggeredBoxEnv(), checkpoint=str(checkpoint))
        env.reset(seed=seed)
        rewards, pending_reset = [], False
        for a in actions:
            if pending_reset:  # NEXT_STEP: this step only resets the sub-env
                env.reset()
                rewards.append(0.0)
                pending_reset = False
                continue
            _, r, terminated, _, _ = env.step(a[i])
            rewards.append(r)
            if terminated:
                if same_step:
                    env.reset()
                else:
                    pending_reset = True
        out.append(rewards)
    return np.array(out).T


@pytest.mark.parametrize("autoreset_mode", [gym.vector.AutoresetMode.NEXT_STEP, gym.vector.AutoresetMode.SAME_STEP])
def test_vector_rewards_when_sub_envs_end_on_different_steps(reach_checkpoint, autoreset_mode):
    seeds, steps = [0, 1, 2], 14
    actions = np.random.default_rng(4).uniform(-1, 1, (steps, 3, 1)).astype(np.float32)
    vec = LearnedGraphRewardVector(
        gym.make_vec("GraphIRLTest/Staggered-v0", num_envs=3, vector_kwargs={"autoreset_mode": autoreset_mode}),
        checkpoint=str(reach_checkpoint))
    reward_wrapper = functools.partial(LearnedGraphReward, checkpoint=str(reach_checkpoint))
    wrapped_one_by_one = gym.make_vec("GraphIRLTest/Staggered-v0", num_envs=3,
                                      vector_kwargs={"autoreset_mode": autoreset_mode}, wrappers=[reward_wrapper])
    vec.reset(seed=seeds)
    wrapped_one_by_one.reset(seed=seeds)
    rewards = []
    for a in actions:
        _, r, _, _, info = vec.step(a)
        _, _, _, _, reference_info = wrapped_one_by_one.step(a)
        rewards.append(r)
        # Masks False, and values 0, where a sub-env was only reset (or reset within the step)
        for where, reference in ((info, reference_info),
                                 (info.get("final_info", {}), reference_info.get("final_info", {}))):
            for key in ("_env_reward", "_learned_reward"):
                np.testing.assert_array_equal(where.get(key, np.zeros(3, bool)), reference.get(key, np.zeros(3, bool)))
            for key in ("env_reward", "learned_reward"):
                np.testing.assert_allclose(where.get(key, np.zeros(3)), reference.get(key, np.zeros(3)), rtol=1e-5)
    rewards = np.array(rewards)
    expected = _staggered_reference(reach_checkpoint, seeds, actions, autoreset_mode == gym.vector.AutoresetMode.SAME_STEP)
    np.testing.assert_allclose(rewards, expected, rtol=1e-5)
    if autoreset_mode == gym.vector.AutoresetMode.NEXT_STEP:
        assert (rewards == 0.0).sum() == (expected == 0.0).sum() > 0
        assert not (rewards == 0.0).all(axis=1).any(), "no step resets every sub-env at once"


def test_vector_wrapper_takes_an_unregistered_spec(reach_checkpoint):
    spec = dataclasses.replace(gym.spec("GraphIRLTest/Staggered-v0"), id="GraphIRLTest/NotRegistered-v0")
    vec = LearnedGraphRewardVector(gym.make_vec(spec, num_envs=2), checkpoint=str(reach_checkpoint))
    vec.reset(seed=[0, 1])
    assert np.isfinite(vec.step(np.zeros((2, 1), np.float32))[1]).all()


def test_vector_wrapper_takes_make_vec_with_gym_make_arguments(reach_checkpoint):
    # make_vec keeps make's own arguments in the spec's kwargs; the env would refuse them.
    vec = LearnedGraphRewardVector(
        gym.make_vec(REACH, num_envs=2, obs_mode="state", max_episode_steps=3, disable_env_checker=True),
        checkpoint=str(reach_checkpoint))
    vec.reset(seed=0)
    truncated = [vec.step(np.zeros((2, 2), np.float32))[3] for _ in range(3)]
    assert not truncated[1].any() and truncated[2].all()


def test_vector_wrapper_closes_its_probe_env_when_the_reward_does_not_fit(tmp_path, monkeypatch):
    closed = []
    monkeypatch.setattr(StaggeredBoxEnv, "close", lambda self: closed.append(self), raising=False)
    push = fake_checkpoint(tmp_path / "push.safetensors", ("gripper", "cube", "goal"))
    vec = gym.make_vec("GraphIRLTest/Staggered-v0", num_envs=2)
    with pytest.raises(RewardMismatchError):
        LearnedGraphRewardVector(vec, checkpoint=str(push))
    assert len(closed) == 1, "the sub-env made to read the task's nodes must be closed"


def test_package_exports_both_wrappers():
    assert graphirl_envs.LearnedGraphReward is LearnedGraphReward
    assert graphirl_envs.LearnedGraphRewardVector is LearnedGraphRewardVector


def test_shipped_names_and_paths_never_shadow_each_other(tmp_path, monkeypatch, reach_checkpoint):
    import shutil

    from graphirl_envs import pretrained

    monkeypatch.chdir(tmp_path)
    # A file in the working directory named like a shipped reward: the bare name is the shipped one.
    shutil.copy(reach_checkpoint, tmp_path / "xarm_reach")
    shutil.copy(reach_checkpoint, tmp_path / "xarm_reach.safetensors")
    env = gym.make(REACH, obs_mode="state").unwrapped
    assert pretrained.resolve("xarm_reach", env) == pretrained.PRETRAINED_DIR / "xarm_reach.safetensors"
    assert pretrained.resolve("./xarm_reach", env).resolve() == tmp_path / "xarm_reach"
    assert pretrained.resolve("xarm_reach.safetensors", env).resolve() == tmp_path / "xarm_reach.safetensors"
    # A Path is always a file, bare or not; the spec records it as one.
    from pathlib import Path

    assert pretrained.resolve(Path("xarm_reach"), env).resolve() == tmp_path / "xarm_reach"
    assert pretrained.spec_argument(Path("xarm_reach")) == str(tmp_path / "xarm_reach")
    assert pretrained.spec_argument("xarm_reach") == "xarm_reach"
    # An absolute path is that file, even where a shipped file of the same name exists.
    mine = tmp_path / "sub" / "xarm_reach"
    mine.parent.mkdir()
    shutil.copy(reach_checkpoint, mine)
    assert pretrained.resolve(str(mine), env) == mine
    with pytest.raises(FileNotFoundError, match="no shipped reward named 'mine'.*./mine.safetensors"):
        pretrained.resolve("mine", env)


def test_relative_checkpoint_paths_are_recorded_absolute(tmp_path, monkeypatch, reach_checkpoint):
    import shutil

    monkeypatch.chdir(tmp_path)
    shutil.copy(reach_checkpoint, tmp_path / "mine.safetensors")
    env = LearnedGraphReward(gym.make(REACH, obs_mode="state"), checkpoint="mine.safetensors")
    recorded = env.spec.additional_wrappers[-1].kwargs["checkpoint"]
    assert recorded == str(tmp_path / "mine.safetensors")
    monkeypatch.chdir(tmp_path.parent)
    assert isinstance(gym.make(env.spec), LearnedGraphReward)  # rebuilt from another directory
    shipped = LearnedGraphReward(gym.make(REACH, obs_mode="state"), checkpoint="xarm_reach_mlp")
    assert shipped.spec.additional_wrappers[-1].kwargs["checkpoint"] == "xarm_reach_mlp"


def test_path_checkpoint_is_recorded_as_a_string(reach_checkpoint):
    env = LearnedGraphReward(gym.make(REACH, obs_mode="state"), checkpoint=reach_checkpoint)
    assert env.spec.additional_wrappers[-1].kwargs["checkpoint"] == str(reach_checkpoint)
    env.spec.to_json()


def test_sb3_vec_env_matches_single_envs_with_one_call_per_step(reach_checkpoint):
    from stable_baselines3.common.env_util import make_vec_env

    from graphirl_envs.sb3 import VecLearnedGraphReward

    seeds, steps = [21, 22], 15
    actions = np.random.default_rng(2).uniform(-1, 1, (steps, 2, 2)).astype(np.float32)
    venv = VecLearnedGraphReward(make_vec_env(REACH, n_envs=2, env_kwargs={"obs_mode": "state"}),
                                 checkpoint=str(reach_checkpoint))
    calls = _count_predict_calls(venv.reward_model)
    for i, seed in enumerate(seeds):
        venv.env_method("reset", seed=seed, indices=[i])
    rewards = []
    for a in actions:
        venv.step_async(a)
        _, r, _, infos = venv.step_wait()
        rewards.append(r)
        assert infos[0]["learned_reward"] == pytest.approx(float(r[0]))
    np.testing.assert_allclose(np.array(rewards), _single_env_rewards(reach_checkpoint, seeds, actions), rtol=1e-5)
    assert calls == [2] * steps


def test_sac_training_envs_share_one_reward_call_per_step(reach_checkpoint):
    from graphirl_envs.sb3 import VecLearnedGraphReward
    from graphirl_envs.rl import SACArgs
    from graphirl_envs.rl.envs import make_training_venv

    venv = make_training_venv(SACArgs(env_id=REACH, checkpoint=str(reach_checkpoint), n_envs=3))
    calls = _count_predict_calls(venv.venv.reward_model)
    venv.seed(0)
    venv.reset()
    for _ in range(4):
        venv.step(np.zeros((3, 2), np.float32))
    assert calls == [3] * 4
    env_venv = make_training_venv(SACArgs(env_id=REACH, reward="env", n_envs=1))
    assert not isinstance(env_venv.venv, VecLearnedGraphReward)  # the env's own reward, not a learned one
    env_venv.reset()
    _, reward, _, infos = env_venv.step(np.zeros((1, 2), np.float32))
    assert reward[0] == pytest.approx(-infos[0]["goal_distance"] ** 2, rel=1e-6) and "learned_reward" not in infos[0]


def test_wrapped_env_and_reward_copy_and_pickle():
    import copy
    import pickle

    env = LearnedGraphReward(gym.make(REACH, obs_mode="state"))
    env.reset(seed=3)
    twin = copy.deepcopy(env)
    action = np.array([0.4, -0.2], dtype=np.float32)
    _, reward, *_ = env.step(action)
    _, twin_reward, *_ = twin.step(action)
    assert reward == twin_reward
    model = env.reward_model
    restored = pickle.loads(pickle.dumps(model))
    boxes, visible = env.unwrapped.node_boxes()
    for batch in (1, 80):  # the numpy path and the torch path
        many, seen = np.repeat(boxes[None], batch, 0), np.repeat(visible[None], batch, 0)
        np.testing.assert_array_equal(restored.predict(many, seen), model.predict(many, seen))


def test_async_vector_env_of_wrapped_envs_does_not_deadlock():
    """gymnasium builds one wrapped env in the parent before forking the workers: the
    reward's set-up must not start torch's OpenMP threads there, or every worker
    hangs in its first torch product."""
    import os
    import textwrap

    script = textwrap.dedent(
        """
        import gymnasium as gym, numpy as np, torch, graphirl_envs
        from graphirl_envs import LearnedGraphReward
        torch.set_num_threads(2)  # a thread pool to inherit, as on any multi-core machine
        vec = gym.make_vec("GraphIRL/XArmReach-v0", 2, vectorization_mode="async",
                           wrappers=[LearnedGraphReward], obs_mode="state")
        vec.reset(seed=0)
        _, reward, *_ = vec.step(np.zeros((2, 2), dtype=np.float32))
        vec.close()
        print("rewards", reward)
        """
    )
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    # Its own process group, so a hang takes its forked workers down with it.
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, env=env, start_new_session=True)
    try:
        stdout, stderr = child.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(child.pid, 9)
        child.communicate()
        pytest.fail("the async vector env of LearnedGraphReward envs hung")
    assert child.returncode == 0, stderr
    assert "rewards [-" in stdout


def test_sac_smoke_run(tmp_path, reach_checkpoint):
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "graphirl_envs.train_sac", "--env-id", REACH, "--checkpoint", str(reach_checkpoint),
         "--total-steps", "400", "--n-envs", "2", "--learning-starts", "100", "--eval-every", "200",
         "--eval-episodes", "2", "--video-episodes", "1", "--n-steps", "3", "--no-progress", "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr
    for name in ("metrics.json", "metrics.csv", "learning_curve.png", "eval.mp4", "policy.safetensors"):
        assert (out / name).is_file(), name
    import av

    with av.open(str(out / "eval.mp4")) as video:  # one episode, its 50 steps and the first frame, in H.264
        assert video.streams.video[0].codec_context.name == "h264" and sum(1 for _ in video.decode(video=0)) == 51
    import json

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["config"]["n_steps"] == 3
    from reward_models.checkpoint import read_metadata

    assert json.loads((out / "config.json").read_text())["reward_used"] == {
        "kind": "learned", "checkpoint": str(reach_checkpoint.absolute()), "shipped": False,
        "tensor_sha256": read_metadata(reach_checkpoint)["tensor_sha256"], "distance": "l2"}
    # It ends by saying what it wrote where.
    assert f"wrote {out}/" in result.stdout and "policy.safetensors" in result.stdout.split("wrote")[-1]
    assert f"({reach_checkpoint.absolute()}, weights sha256 " in result.stdout
    rows = metrics["evaluations"]
    assert [r["steps"] for r in rows] == [0, 200, 400]
    assert all(np.isfinite(r["return"]) and r["return"] < 0 for r in rows)
    from graphirl_envs.rl import SavedPolicy, evaluate

    env = LearnedGraphReward(gym.make(REACH, obs_mode="state"), checkpoint=str(reach_checkpoint))
    replay = evaluate(SavedPolicy(out / "policy.safetensors", env.action_space), env, 2, seed=1_000_000)
    assert replay["return"] == rows[-1]["return"]


def test_sac_obs_normalisation_statistics_are_saved_with_the_policy(tmp_path, reach_checkpoint):
    import json

    from safetensors import safe_open

    from graphirl_envs.rl import SACArgs, SavedPolicy, evaluate, train

    out = tmp_path / "norm"
    train(SACArgs(env_id=REACH, checkpoint=str(reach_checkpoint), total_steps=300, n_envs=2, learning_starts=100,
                  eval_every=300, eval_episodes=1, video_episodes=0, normalize_obs=True, progress=False, out=out))
    env = gym.make(REACH, obs_mode="state")
    starts = np.stack([env.reset(seed=k)[0] for k in range(20)])
    with safe_open(str(out / "policy.safetensors"), "np") as fh:
        mean, var = fh.get_tensor("obs_normalization.mean"), fh.get_tensor("obs_normalization.var")
        assert float(fh.metadata()["obs_normalization_epsilon"]) > 0
    assert mean.shape == var.shape == env.observation_space.shape
    # Running statistics of what the policy saw: the TCP's position stays near where
    # episodes start, and it moved (positive variance) in x and y.
    np.testing.assert_allclose(mean[:3], starts[:, :3].mean(axis=0), atol=0.15)
    assert (var[:2] > 1e-4).all()
    # The saved file alone (weights and statistics) replays the final evaluation.
    policy = SavedPolicy(out / "policy.safetensors", env.action_space)
    final = json.loads((out / "metrics.json").read_text())["evaluations"][-1]
    replay = evaluate(policy, LearnedGraphReward(env, checkpoint=str(reach_checkpoint)), 1, seed=1_000_000)
    assert replay["return"] == final["return"]  # the same policy, the same float32 ops
    without = SavedPolicy(out / "policy.safetensors", env.action_space)
    without.normalisation = None
    obs = starts[0]
    assert not np.allclose(policy(obs), without(obs), atol=1e-3)  # the statistics do matter
    with pytest.raises(ValueError, match=r"observation of shape \(2, 6\); this policy \(of GraphIRL/XArmReach-v0\) "
                                         r"takes one state vector of shape \(12,\)"):
        policy(obs.reshape(2, 6))
    # Files that are not a whole actor, or whose statistics do not fit it, are refused on load.
    from safetensors.numpy import load_file, save_file

    tensors = load_file(str(out / "policy.safetensors"))
    with safe_open(str(out / "policy.safetensors"), "np") as fh:
        metadata = fh.metadata()
    broken = {
        "no mu": ({k: v for k, v in tensors.items() if not k.startswith("mu.")}, metadata,
                  r"not a whole actor \(missing tensors \['mu.weight', 'mu.bias'\]\)"),
        "no epsilon": (tensors, {k: v for k, v in metadata.items() if k != "obs_normalization_epsilon"},
                       "without a valid epsilon and clip"),
        "short statistics": ({**tensors, "obs_normalization.mean": tensors["obs_normalization.mean"][:5]}, metadata,
                             r"statistics of shapes \(5,\) and \(12,\) for an actor of 12 inputs"),
    }
    for name, (edited, edited_metadata, message) in broken.items():
        save_file(edited, str(tmp_path / "broken.safetensors"), metadata=edited_metadata)
        with pytest.raises(ValueError, match=message):
            SavedPolicy(tmp_path / "broken.safetensors", env.action_space)


def test_sac_training_restores_the_callers_torch_threads_and_leaves_no_temp_folders(tmp_path, reach_checkpoint,
                                                                                    monkeypatch):
    import tempfile

    from graphirl_envs.rl import SACArgs, train

    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    previous = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        train(SACArgs(env_id=REACH, checkpoint=str(reach_checkpoint), total_steps=40, n_envs=2, learning_starts=20,
                      eval_every=20, eval_episodes=1, video_episodes=0, torch_threads=1, progress=False,
                      out=tmp_path / "run"))
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(previous)
    assert not list((tmp_path / "tmp").iterdir()), "SB3's default logger writes SB3-<date> folders there"


@pytest.mark.parametrize("field, value", [("eval_every", 0), ("eval_episodes", 0), ("n_envs", 0), ("total_steps", -5)])
def test_sac_refuses_counts_below_one(field, value):
    from graphirl_envs.rl import SACArgs, train

    with pytest.raises(ValueError, match=f"{field} must be at least 1, got {value}"):
        train(SACArgs(env_id=REACH, **{field: value}))


@pytest.mark.parametrize("fields, message", [
    ({"gamma": 5.0}, r"gamma must be in \(0, 1\], got 5.0"),
    ({"tau": float("nan")}, r"tau must be in \(0, 1\], got nan"),
    ({"learning_rate": float("inf")}, "learning_rate must be a finite number > 0, got inf"),
    ({"net_arch": (0,)}, r"net_arch needs one or more widths of at least 1, got \[0\]"),
    ({"net_arch": ()}, r"net_arch needs one or more widths of at least 1, got \[\]"),
    ({"seed": -1}, r"seed must be from 0 to 2\*\*32 - 1"),
    ({"reward": "env", "checkpoint": "xarm_reach"}, "checkpoint and distance choose the learned reward"),
    ({"reward": "env", "distance": "squared"}, "checkpoint and distance choose the learned reward"),
    ({"distance": "cosine"}, r"distance must be one of \('l2', 'squared'\)"),
    ({"buffer_size": 0}, "buffer_size must be at least 1"),
    ({"env_id": "GraphIRL/XArmPush-v0", "her": True, "learning_starts": 10},
     r"her needs learning_starts of at least one episode \(50 steps of GraphIRL/XArmPush-v0\), got 10"),
])
def test_sac_refuses_bad_values_and_options_it_would_ignore_before_writing(tmp_path, fields, message):
    from graphirl_envs.rl import SACArgs, train

    with pytest.raises(ValueError, match=message):
        train(SACArgs(**{"env_id": REACH, "out": tmp_path / "run", **fields}))
    assert not (tmp_path / "run").exists()


def test_sac_command_line_documents_every_option_and_checks_choices(capsys):
    from pathlib import Path

    from graphirl_envs.rl import SACArgs, parse_args

    push = "GraphIRL/XArmPush-v0"
    args = parse_args(["--env-id", push, "--net-arch", "64", "32", "--no-progress", "--buffer-size", "5000",
                       "--distance", "squared", "--out", "runs/x"])
    assert args == SACArgs(env_id=push, net_arch=(64, 32), progress=False, buffer_size=5000, distance="squared",
                           out=Path("runs/x"))
    assert parse_args([]) == SACArgs()
    with pytest.raises(SystemExit):
        parse_args(["--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    for f in dataclasses.fields(SACArgs):
        option = "--" + f.name.replace("_", "-")
        assert f"{option} " in help_text or f"{option}," in help_text
        assert f.metadata["help"].split()[0] in help_text  # every option's help reaches --help
    with pytest.raises(SystemExit):
        parse_args(["--reward", "sparse"])
    assert "invalid choice: 'sparse'" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # checked values are usage errors too, not tracebacks
        parse_args(["--net-arch"])
    assert "error: net_arch needs one or more widths of at least 1, got []" in capsys.readouterr().err


def test_sac_config_records_the_shipped_reward_it_trains_with_and_refuses_reward_ids():
    from graphirl_envs import pretrained
    from graphirl_envs.rl import SACArgs, check_args
    from graphirl_envs.rl.outputs import reward_used
    from reward_models.checkpoint import read_metadata

    env = LearnedGraphReward(gym.make(REACH, obs_mode="state"), distance="squared")
    assert reward_used(SACArgs(distance="squared"), env) == {
        "kind": "learned", "checkpoint": "xarm_reach", "shipped": True, "distance": "squared",
        "tensor_sha256": read_metadata(pretrained.resolve("xarm_reach"))["tensor_sha256"]}
    assert reward_used(SACArgs(reward="env"), gym.make(REACH)) == {"kind": "env"}
    with pytest.raises(ValueError, match="has the learned reward built in.*--env-id GraphIRL/XArmReach-v0"):
        check_args(SACArgs(env_id="GraphIRL/XArmReach-GraphIRL-v0"))


def test_sac_refuses_n_step_returns_for_the_image_policy():
    from graphirl_envs.rl import SACArgs, train

    with pytest.raises(ValueError, match="n_steps > 1 needs policy='state'"):
        train(SACArgs(env_id=REACH, policy="multiview", n_steps=3))


def test_sac_rerun_without_video_leaves_no_old_video(tmp_path, reach_checkpoint):
    from graphirl_envs.rl import SACArgs, train

    out = tmp_path / "run"
    out.mkdir()
    (out / "eval.mp4").write_bytes(b"an earlier run's video")
    train(SACArgs(env_id=REACH, checkpoint=str(reach_checkpoint), total_steps=20, n_envs=2, learning_starts=10,
                  eval_every=20, eval_episodes=1, video_episodes=0, progress=False, out=out))
    assert (out / "policy.safetensors").is_file() and not (out / "eval.mp4").exists()


def test_sac_run_interrupted_in_an_old_run_folder_leaves_none_of_the_old_files(tmp_path, reach_checkpoint,
                                                                               monkeypatch):
    from filelock import FileLock
    from stable_baselines3 import SAC

    from graphirl_envs.rl import SACArgs, train
    from graphirl_envs.rl.outputs import RUN_FILES

    out = tmp_path / "run"
    out.mkdir()
    for name in RUN_FILES:
        (out / name).write_bytes(b"an earlier run's")
    (out / "notes.txt").write_text("the user's own")

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(SAC, "learn", interrupted)
    args = SACArgs(env_id=REACH, checkpoint=str(reach_checkpoint), total_steps=20, n_envs=2, learning_starts=10,
                   eval_every=20, eval_episodes=1, video_episodes=0, progress=False, out=out)
    with pytest.raises(KeyboardInterrupt):
        train(args)
    left = {p.name for p in out.iterdir() if not p.name.startswith(".")}
    assert left == {"config.json", "metrics.json", "notes.txt"}  # this run's, up to its first evaluation
    assert b"an earlier run's" not in (out / "config.json").read_bytes()
    with FileLock(out / ".train_sac.lock"):  # another run holding the folder
        with pytest.raises(RuntimeError, match="SAC output folder .* is in use by another run"):
            train(args)


@pytest.mark.parametrize("fields, error, message", [
    ({"checkpoint": "xarm_pushh"}, FileNotFoundError, "no shipped reward named 'xarm_pushh'"),
    ({"checkpoint": "xarm_push"}, ValueError, "was trained on nodes"),  # Push's reward on Reach
    ({"env_id": "GraphIRL/Nope-v0"}, gym.error.Error, "Nope"),
    ({"env_id": "GraphIRL/SweepToTop-Gripper-Standard-v0", "her": True, "learning_starts": 100}, ValueError,
     "her needs an xArm task"),
])
def test_a_sac_run_that_cannot_start_leaves_the_earlier_runs_files(tmp_path, capsys, fields, error, message):
    from graphirl_envs.rl import SACArgs, parse_args, train
    from graphirl_envs.rl.outputs import RUN_FILES

    out = tmp_path / "run"
    out.mkdir()
    for name in RUN_FILES:
        (out / name).write_bytes(b"an earlier run's")
    args = SACArgs(**{"env_id": REACH, "progress": False, "out": out, **fields})
    with pytest.raises(error, match=message):
        train(args)
    argv = [f"--{k.replace('_', '-')}" + ("" if v is True else f"={v}") for k, v in fields.items()]
    with pytest.raises(SystemExit):  # on the command line, a usage error
        parse_args(["--out", str(out), *argv], check_env=True)
    err = capsys.readouterr().err
    assert message in err
    if message == "was trained on nodes":  # the env is the default one: perhaps --env-id was forgotten
        assert f"(--env-id is {REACH} unless given)" in err
    assert all((out / name).read_bytes() == b"an earlier run's" for name in RUN_FILES)


def test_sac_eval_every_below_n_envs_evaluates_once_per_interval(tmp_path, reach_checkpoint):
    import json

    from graphirl_envs.rl import SACArgs, train

    train(SACArgs(env_id=REACH, checkpoint=str(reach_checkpoint), total_steps=40, n_envs=4, learning_starts=20,
                  eval_every=3, eval_episodes=1, video_episodes=0, progress=False, out=tmp_path / "run"))
    steps = [r["steps"] for r in json.loads((tmp_path / "run" / "metrics.json").read_text())["evaluations"]]
    assert steps == sorted(set(steps)) and steps[0] == 0 and steps[-1] == 40
    assert len(steps) == 11  # every vector step of 4 env steps, once each: 0, 4, ..., 40


def test_sac_obs_normalisation_refuses_image_policies():
    from graphirl_envs.rl import SACArgs, train

    with pytest.raises(ValueError, match="normalize_obs needs policy='state'"):
        train(SACArgs(env_id=REACH, policy="multiview", normalize_obs=True))


def test_sac_multiview_image_policy_smoke_run(tmp_path, reach_checkpoint):
    out = tmp_path / "images"
    result = subprocess.run(
        [sys.executable, "-m", "graphirl_envs.train_sac", "--env-id", REACH, "--checkpoint", str(reach_checkpoint),
         "--policy", "multiview", "--total-steps", "120", "--n-envs", "1", "--learning-starts", "60",
         "--batch-size", "16", "--buffer-size", "500", "--eval-every", "120", "--eval-episodes", "1",
         "--video-episodes", "0", "--no-progress", "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr
    import json

    rows = json.loads((out / "metrics.json").read_text())["evaluations"]
    assert [r["steps"] for r in rows] == [0, 120] and (out / "policy.safetensors").is_file()
