"""What an image reward costs: render plus encoder per env step, and training speed.

    python bench/bench_image_reward.py [--steps 100] [--repeats 5] [--train-iterations 10]

Per env step (state-mode envs, one torch thread, CPU time of this process): the
reward camera's render at the encoder's 112 px, the encoder on that frame, and the
whole ``LearnedImageReward`` step against the plain env's step, back to back in each
repeat; single env and 8 envs (``LearnedImageRewardVector`` over a sync vector env,
one encoder call for 8 frames; per env step). The share of a SAC learner step is
against one stable-baselines3 SAC gradient step with ``graphirl_envs.train_sac``'s
defaults (2x256 MLPs, batch 256) on the same env. Training: iterations per second of
``ImageTrainer.step`` (4 videos x 15 frames at 112 px, augmented) for each encoder.
Step timings are medians of the repeats, in microseconds; training rates are of CPU time too.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import graphirl_envs  # noqa: F401  (headless GL before mujoco loads)

import gymnasium as gym
import numpy as np
import torch

from graphirl_envs.image_wrappers import LearnedImageReward, LearnedImageRewardVector, RewardCamera
from reward_models.image.checkpoint import ImageRewardCheckpoint, save_image_checkpoint
from reward_models.image.encoders import ImageEncoder
from reward_models.image.reward import ImageReward

CLOCK = time.process_time
TASKS = ["GraphIRL/XArmReach-v0", "GraphIRL/SweepToTop-Gripper-Diverse-v0"]
ENCODERS = ["small_cnn", "resnet18"]


def make_checkpoint(folder: Path, encoder_name: str) -> Path:
    torch.manual_seed(0)
    encoder = ImageEncoder(encoder_name, 32, 112).eval()
    checkpoint = ImageRewardCheckpoint(encoder=encoder, goal_embedding=torch.zeros(32),
                                       scale={"l2": 1.0, "squared": 1.0}, method="xirl")
    return save_image_checkpoint(folder / f"{encoder_name}.safetensors", checkpoint)


def timed(fn, count: int) -> float:
    start = CLOCK()
    for _ in range(count):
        fn()
    return (CLOCK() - start) / count * 1e6


def run_steps(env, actions, vector: bool) -> float:
    env.reset(seed=0)
    start = CLOCK()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if not vector and (terminated or truncated):
            env.reset()
    return (CLOCK() - start) / (len(actions) * (actions.shape[1] if vector else 1)) * 1e6


def sac_learner_step_us(env_id: str, repeats: int) -> float:
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", gym.make(env_id, obs_mode="state"), batch_size=256, learning_starts=0,
                policy_kwargs={"net_arch": [256, 256]}, verbose=0, seed=0, device="cpu")
    model.learn(600)  # fills the buffer (and runs 600 updates: warm)
    return statistics.median(timed(lambda: model.train(gradient_steps=1, batch_size=256), 50) for _ in range(repeats))


def step_costs(env_id: str, checkpoint: Path, steps: int, repeats: int) -> dict:
    plain = gym.make(env_id, obs_mode="state")
    wrapped = LearnedImageReward(gym.make(env_id, obs_mode="state"), checkpoint=str(checkpoint))
    reward = ImageReward.load(checkpoint)
    wrapped.reset(seed=0)
    camera = RewardCamera(wrapped.unwrapped, reward.image_size)
    frame = camera()[None]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, *plain.action_space.shape)).astype(np.float32)
    vec_plain = gym.make_vec(env_id, 8, obs_mode="state")
    vec_wrapped = LearnedImageRewardVector(gym.make_vec(env_id, 8, obs_mode="state"), checkpoint=str(checkpoint))
    vec_actions = rng.uniform(-1, 1, (max(steps // 8, 5), 8, *plain.action_space.shape)).astype(np.float32)
    frames8 = np.repeat(frame, 8, axis=0)
    rows = {k: [] for k in ("render", "encoder", "added", "encoder8", "added8")}
    for _ in range(repeats):
        rows["render"].append(timed(camera, steps))
        rows["encoder"].append(timed(lambda: reward.predict(frame), steps))
        rows["added"].append(run_steps(wrapped, actions, False) - run_steps(plain, actions, False))
        rows["encoder8"].append(timed(lambda: reward.predict(frames8), max(steps // 8, 5)) / 8)
        rows["added8"].append(run_steps(vec_wrapped, vec_actions, True) - run_steps(vec_plain, vec_actions, True))
    for env in (plain, wrapped, vec_plain, vec_wrapped):
        env.close()
    return {k: statistics.median(v) for k, v in rows.items()}


def training_iterations_per_second(encoder_name: str, iterations: int, augment: bool) -> float:
    from reward_models.image.frames import FrameVideo, ImageAugmentConfig
    from reward_models.image.synthetic import moving_square_videos
    from reward_models.image.train import ImageTrainConfig, ImageTrainer

    videos = [FrameVideo(f"v{i}", v) for i, v in enumerate(moving_square_videos(8, frames=40, size=112, seed=0))]
    config = ImageTrainConfig(data="unused", output="unused.safetensors", encoder=encoder_name,
                              augment=ImageAugmentConfig(enabled=augment))
    trainer = ImageTrainer(config, videos, np.random.default_rng(0))
    trainer.step()
    start = CLOCK()
    for _ in range(iterations):
        trainer.step()
    return iterations / (CLOCK() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--train-iterations", type=int, default=10)
    parser.add_argument("--tasks", nargs="+", default=TASKS)
    parser.add_argument("--encoders", nargs="+", default=ENCODERS)
    parser.add_argument("--parts", nargs="+", default=["steps", "train"], choices=["steps", "train"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, 1 thread, CPU time; medians of {args.repeats} repeats\n")
    if "steps" in args.parts:
        step_table(args)
    if "train" in args.parts:
        train_table(args)


def step_table(args) -> None:
    print("| env | encoder | render (us) | encoder (us) | wrapper adds, single (us/step) | encoder, 8 envs "
          "(us/env step) | wrapper adds, 8 envs (us/env step) | SAC learner step (us) | single step / learner step |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for env_id in args.tasks:
            learner = sac_learner_step_us(env_id, args.repeats)
            for name in args.encoders:
                checkpoint = make_checkpoint(Path(tmp), name)
                steps = args.steps if name == "small_cnn" else max(10, args.steps // 10)
                cost = step_costs(env_id, checkpoint, steps, args.repeats)
                print(f"| {env_id.split('/')[-1]} | {name} | {cost['render']:.0f} | {cost['encoder']:.0f} | "
                      f"{cost['added']:.0f} | {cost['encoder8']:.0f} | {cost['added8']:.0f} | {learner:.0f} | "
                      f"{cost['added'] / learner:.2f} |", flush=True)


def train_table(args) -> None:
    print("\n| encoder | training iterations / s, augmented | without augmentation |")
    print("|---|---|---|")
    for name in args.encoders:
        iterations = args.train_iterations if name == "small_cnn" else max(2, args.train_iterations // 5)
        rates = [training_iterations_per_second(name, iterations, augment) for augment in (True, False)]
        print(f"| {name} | {rates[0]:.2f} | {rates[1]:.2f} |", flush=True)


if __name__ == "__main__":
    main()
