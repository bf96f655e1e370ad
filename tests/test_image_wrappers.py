"""LearnedImageReward and its vector and SB3 versions: rendered frames, replaced rewards, refusals."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("torch")

import graphirl_envs  # noqa: E402
from graphirl_envs.image_wrappers import (LearnedImageReward, LearnedImageRewardVector, RenderRewardView,  # noqa: E402
                                          RewardCamera)
from graphirl_envs.wrappers import LearnedGraphReward  # noqa: E402
from reward_models.checkpoint import CheckpointError  # noqa: E402

REACH = "GraphIRL/XArmReach-v0"
SWEEP = "GraphIRL/SweepToTop-Gripper-Standard-v0"
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def image_checkpoint(tmp_path_factory):
    """A briefly trained 32 px XIRL reward on moving-square videos (the env's frames are resized)."""
    from graphirl_envs.video import write_mp4
    from reward_models.image.synthetic import moving_square_videos
    from reward_models.image.train import ImageTrainConfig, train

    root = tmp_path_factory.mktemp("image_reward")
    for index, video in enumerate(moving_square_videos(4, frames=12, size=32, seed=0)):
        write_mp4(root / "videos" / f"v{index}.mp4", video, 25.0, codec="mp4v")
    return train(ImageTrainConfig(data=str(root / "videos"), output=str(root / "xirl.safetensors"), image_size=32,
                                  iterations=2, frames_per_video=6, videos_per_batch=2, heldout_fraction=0.0,
                                  progress=False))


@pytest.mark.parametrize("obs_mode", ["state", "multiview"])
def test_reward_is_the_image_reward_of_the_rendered_frame_and_keeps_the_env_reward(image_checkpoint, obs_mode):
    from reward_models.image.reward import ImageReward

    env = LearnedImageReward(gym.make(REACH, obs_mode=obs_mode), checkpoint=str(image_checkpoint))
    plain = gym.make(REACH, obs_mode=obs_mode)
    reward_model = ImageReward.load(image_checkpoint)
    env.reset(seed=3)
    plain.reset(seed=3)
    for action in np.random.default_rng(0).uniform(-1, 1, (4, *env.action_space.shape)).astype(np.float32):
        obs, reward, _, _, info = env.step(action)
        plain_obs, env_reward, _, _, _ = plain.step(action)
        frame = env.unwrapped.camera_views(32, ("third_person",))["third_person"]
        assert reward == pytest.approx(float(reward_model.predict(frame[None])[0]), rel=1e-5)
        assert info["learned_reward"] == reward and info["env_reward"] == env_reward
        assert reward != env_reward
        if obs_mode == "state":
            np.testing.assert_array_equal(obs, plain_obs)


def test_sweep_to_top_state_mode_renders_its_allocentric_view(image_checkpoint):
    env = LearnedImageReward(gym.make(SWEEP, obs_mode="state"), checkpoint=str(image_checkpoint))
    env.reset(seed=0)
    _, reward, _, _, info = env.step(env.action_space.sample())
    frame = RewardCamera(env.unwrapped, 32)()
    assert frame.shape == (32, 32, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, env.unwrapped.camera_views(32)["allocentric"])
    assert np.isfinite(reward) and info["learned_reward"] == reward and "env_reward" in info


def test_vector_rewards_equal_single_ones(image_checkpoint):
    envs = LearnedImageRewardVector(gym.make_vec(REACH, 3, obs_mode="state"), checkpoint=str(image_checkpoint))
    singles = [LearnedImageReward(gym.make(REACH, obs_mode="state"), checkpoint=str(image_checkpoint))
               for _ in range(3)]
    envs.reset(seed=[10, 11, 12])
    for k, single in enumerate(singles):
        single.reset(seed=10 + k)
    actions = np.random.default_rng(1).uniform(-1, 1, (5, 3, *singles[0].action_space.shape)).astype(np.float32)
    for step_actions in actions:
        _, rewards, _, _, info = envs.step(step_actions)
        expected = [single.step(a)[1] for single, a in zip(singles, step_actions)]
        np.testing.assert_allclose(rewards, expected, rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(info["learned_reward"], rewards)
        assert info["_learned_reward"].all() and "env_reward" in info


def test_vector_wrapper_refuses_same_step_autoreset(image_checkpoint):
    vec = gym.make_vec(REACH, 2, obs_mode="state", vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})
    with pytest.raises(ValueError, match="SAME_STEP"):
        LearnedImageRewardVector(vec, checkpoint=str(image_checkpoint))


def test_sb3_vector_rewards_equal_single_ones_and_need_the_render_wrapper(image_checkpoint):
    from stable_baselines3.common.env_util import make_vec_env

    from graphirl_envs.image_sb3 import VecLearnedImageReward

    kwargs = {"obs_mode": "state"}
    with pytest.raises(ValueError, match="RenderRewardView"):
        VecLearnedImageReward(make_vec_env(REACH, n_envs=2, env_kwargs=kwargs), checkpoint=str(image_checkpoint))
    with pytest.raises(ValueError, match=r"size \[64\].* takes 32"):
        VecLearnedImageReward(make_vec_env(REACH, n_envs=2, env_kwargs=kwargs, wrapper_class=RenderRewardView,
                                           wrapper_kwargs={"size": 64}), checkpoint=str(image_checkpoint))
    venv = VecLearnedImageReward(make_vec_env(REACH, n_envs=2, seed=5, env_kwargs=kwargs,
                                              wrapper_class=RenderRewardView, wrapper_kwargs={"size": 32}),
                                 checkpoint=str(image_checkpoint))
    singles = [LearnedImageReward(gym.make(REACH, obs_mode="state"), checkpoint=str(image_checkpoint))
               for _ in range(2)]
    venv.reset()
    for k, single in enumerate(singles):
        single.reset(seed=5 + k)  # make_vec_env seeds sub-env k with seed + k
    for step in range(3):
        actions = np.full((2, *singles[0].action_space.shape), 0.3 * (step - 1), np.float32)
        _, rewards, _, infos = venv.step(actions)
        expected = [single.step(a)[1] for single, a in zip(singles, actions)]
        np.testing.assert_allclose(rewards, expected, rtol=1e-5, atol=1e-6)
        assert all("reward_view" not in info and "env_reward" in info for info in infos)


def test_wrong_kind_checkpoints_are_refused_naming_the_right_wrapper(image_checkpoint):
    graph = ROOT / "reward_models" / "pretrained" / "xarm_reach.safetensors"
    with pytest.raises(CheckpointError, match="LearnedGraphReward"):
        LearnedImageReward(gym.make(REACH, obs_mode="state"), checkpoint=str(graph))
    with pytest.raises(CheckpointError, match="LearnedImageReward"):
        LearnedGraphReward(gym.make(REACH, obs_mode="state"), checkpoint=str(image_checkpoint))
    with pytest.raises(ValueError, match="already has a LearnedImageReward"):
        LearnedImageReward(LearnedImageReward(gym.make(REACH, obs_mode="state"), checkpoint=str(image_checkpoint)),
                           checkpoint=str(image_checkpoint))


def test_package_exports_the_image_wrappers_lazily():
    assert graphirl_envs.LearnedImageReward is LearnedImageReward
    assert graphirl_envs.LearnedImageRewardVector is LearnedImageRewardVector


def test_sac_smoke_run_with_an_image_reward(image_checkpoint, tmp_path):
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "graphirl_envs.train_sac", "--env-id", REACH, "--reward", "image",
         "--checkpoint", str(image_checkpoint), "--total-steps", "200", "--n-envs", "2", "--learning-starts", "100",
         "--eval-every", "200", "--eval-episodes", "1", "--video-episodes", "0", "--batch-size", "32",
         "--net-arch", "32", "32", "--no-progress", "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr
    import json

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["config"]["reward"] == "image"
    rows = metrics["evaluations"]
    assert [r["steps"] for r in rows] == [0, 200]
    assert all(np.isfinite(r["return"]) and r["return"] < 0 for r in rows)


def test_shipped_robot_control_tracks_progress_on_expert_episodes():
    """xirl_xarm_reach_robot (the same-domain control): its reward rises along the
    robot's scripted-expert episodes, rendered through the wrapper's camera."""
    from scipy.stats import spearmanr

    from graphirl_envs.experts import expert_episode, make_expert, task_done

    env = LearnedImageReward(gym.make(REACH, obs_mode="state"), checkpoint="xirl_xarm_reach_robot")
    rho = []
    for seed in range(6):
        infos = expert_episode(env, make_expert(env, seed=seed), seed=2000 + seed)
        assert task_done(infos[-1])
        rewards = [i["learned_reward"] for i in infos[1:]]
        rho.append(spearmanr(np.arange(len(rewards)), rewards)[0])
    assert np.mean(rho) >= 0.7, rho


def test_async_vector_rewards_equal_single_ones(image_checkpoint):
    """AsyncVectorEnv: the sub-envs render in their workers (call("camera_views", ...))."""
    script = f"""
import numpy as np, gymnasium as gym, graphirl_envs
from graphirl_envs.image_wrappers import LearnedImageReward, LearnedImageRewardVector
ck = {str(image_checkpoint)!r}
envs = LearnedImageRewardVector(gym.make_vec({REACH!r}, 2, vectorization_mode="async", obs_mode="state"),
                                checkpoint=ck)
singles = [LearnedImageReward(gym.make({REACH!r}, obs_mode="state"), checkpoint=ck) for _ in range(2)]
envs.reset(seed=[1, 2])
for k, single in enumerate(singles):
    single.reset(seed=1 + k)
for t in range(3):
    actions = np.full((2, *envs.single_action_space.shape), 0.2 * t - 0.2, np.float32)
    rewards = envs.step(actions)[1]
    expected = [single.step(a)[1] for single, a in zip(singles, actions)]
    assert np.allclose(rewards, expected, rtol=1e-5, atol=1e-6), (rewards, expected)
envs.close()
print("equal")
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "equal"


def test_rendered_robot_and_sweep_videos_match_their_episodes(tmp_path):
    from graphirl_envs.demos.frames import render_robot_videos, render_sweep_set_videos
    from graphirl_envs.demos.generate import generate_sweep_dataset
    from reward_models.data import load_video
    from reward_models.image.frames import load_videos, read_video

    manifest = render_robot_videos(REACH, tmp_path / "robot", episodes=2, failures=1, size=32)
    assert manifest["episodes"] == 2 and manifest["failures"] == 1
    assert len(load_videos(tmp_path / "robot", 32)) == 2  # failures/ left out
    assert len(list((tmp_path / "robot" / "failures" / "videos").glob("*.mp4"))) == 1
    with pytest.raises(FileExistsError):
        render_robot_videos(REACH, tmp_path / "robot", episodes=1)

    generate_sweep_dataset("LongStick", "Standard", tmp_path / "demos", episodes=1, progress=False)
    folder = tmp_path / "demos" / "sweep" / "Standard" / "LongStick"
    assert render_sweep_set_videos(folder, size=32) == 1
    (boxes,) = folder.glob("boxes/*.npz")
    frames = read_video(folder / "videos" / f"{boxes.stem}.mp4", 32)
    assert len(frames) == load_video(boxes).num_frames
    assert render_sweep_set_videos(folder, size=32) == 0  # already there


def test_rebuild_writes_an_image_reward_with_its_scores(tmp_path):
    import json
    from dataclasses import replace

    from graphirl_envs.rebuild_image_rewards import build, recipes
    from reward_models.image.checkpoint import read_image_metadata

    (recipe,) = [r for r in recipes() if r.name == "xirl_xarm_reach_robot"]
    recipe = replace(recipe, options={**recipe.options, "image_size": 32, "frames_per_video": 6, "eval_every": 0})
    record = build(recipe, tmp_path / "data", tmp_path / "out", iterations=2, robot_episodes=5, check_episodes=2,
                   progress=False)
    assert (tmp_path / "data" / "robot" / "reach" / "videos").is_dir()
    assert json.loads((tmp_path / "out" / "xirl_xarm_reach_robot.json").read_text()) == record
    assert read_image_metadata(tmp_path / "out" / "xirl_xarm_reach_robot.safetensors")["method"] == "xirl"
    assert (tmp_path / "out" / "xirl_xarm_reach_robot_rewards.png").is_file()
    assert record["robot_expert_episodes"]["success"]["episodes"] >= 1
    assert record["iterations"] == 2
