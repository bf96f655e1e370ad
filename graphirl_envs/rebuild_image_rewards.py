"""Rebuild the shipped image rewards (XIRL, TCN, LIFS baselines), with one command.

    python -m graphirl_envs.rebuild_image_rewards --only xirl_xarm_reach_robot
    python -m graphirl_envs.rebuild_image_rewards --only xirl_xarm_reach --data data/demos

Each recipe trains on its videos (rendered first where missing: the robot's own
scripted-expert episodes for the ``_robot`` controls, see
:mod:`graphirl_envs.demos.frames`; the hand demonstrations' mp4s come from
``graphirl-demos hand``), then scores the reward on held-out videos (Kendall's tau)
and on the robot: scripted-expert episodes of the target env, clean and heavily
perturbed, rendered through the reward's camera, with the Spearman correlation of
reward and time, as the graph rewards' robot check
(:func:`graphirl_envs.rebuild_rewards.expert_reward_curves`). Writes
``reward_models/pretrained/<name>.safetensors``, ``<name>.json`` and ``<name>_rewards.png``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graphirl_envs import XARM_TASKS
from graphirl_envs.pretrained import PRETRAINED_DIR


@dataclass(frozen=True)
class ImageRecipe:
    name: str
    method: str
    env_id: str  # the env of the robot check
    videos: str  # relative to the data root
    robot_render: bool  # the videos are the robot's own, rendered by this command when missing
    options: dict = field(default_factory=dict)  # ImageTrainConfig fields beyond the defaults


# CPU-sized settings (docs/image-rewards.md): the small CNN from random weights, lr 1e-4,
# 1,500 iterations, no augmentation. With XIRL's augmentations the small CNN did not
# start to learn in a CPU budget: on the robot's frames its loss stayed at 0.10 for 150
# iterations (held-out tau 0.33, against 0.05 and 0.79 without), on the Reach hand
# videos at 0.088 for 450 (tau -0.02).
CPU_OPTIONS = {"encoder": "small_cnn", "learning_rate": 1e-4, "iterations": 1500, "augment_enabled": False}


def recipes() -> list[ImageRecipe]:
    out = []
    for task in XARM_TASKS.values():
        out.append(ImageRecipe(f"xirl_{task.reward}_robot", "xirl", task.env_id, f"robot/{task.key}/videos", True,
                               {**CPU_OPTIONS, "eval_stride": 1}))
        for method in ("xirl", "tcn", "lifs"):
            out.append(ImageRecipe(f"{method}_{task.reward}", method, task.env_id, f"demos/{task.key}/videos", False,
                                   {**CPU_OPTIONS, "load_stride": 2}))
    return out


def robot_image_curves(reward, env_id: str, episodes: int, seed: int) -> dict:
    """The image reward along scripted-expert episodes of ``env_id`` (noise 0 and 2.0,
    seeds ``seed + k``, as the graph rewards' robot check), grouped by outcome."""
    import gymnasium as gym

    from graphirl_envs.demos.frames import rollout_frames
    from graphirl_envs.experts import make_expert, task_done
    from graphirl_envs.image_wrappers import RewardCamera
    from graphirl_envs.rebuild_rewards import summarise_curves

    env = gym.make(env_id, obs_mode="state")
    camera = RewardCamera(env.unwrapped, reward.image_size)
    curves = {"success": [], "failure": []}
    for episode in range(episodes):
        for noise in (0.0, 2.0):
            frames, infos = rollout_frames(env, make_expert(env, noise_scale=noise, seed=seed + episode), seed + episode, camera)
            curves["success" if task_done(infos[-1]) else "failure"].append(reward.predict(np.stack(frames)))
    env.close()
    return summarise_curves(curves)


def build(recipe: ImageRecipe, data_root: Path, out_dir: Path, seed: int = 0, iterations: int | None = None,
          robot_episodes: int = 100, check_episodes: int = 20, progress: bool = True) -> dict:
    """Train, score and write one image reward; ``robot_episodes`` (and a fifth as many
    failures) are rendered for a ``_robot`` recipe whose videos are missing."""
    from graphirl_envs.demos.frames import render_robot_videos
    from graphirl_envs.rebuild_rewards import plot_expert_curves
    from reward_models.image.checkpoint import read_image_metadata
    from reward_models.image.reward import ImageReward
    from reward_models.image.train import ImageTrainConfig, train
    from reward_models.torch_threads import torch_threads

    videos = data_root / recipe.videos
    if not videos.is_dir():
        if not recipe.robot_render:
            raise SystemExit(f"missing videos {videos}: generate them with `graphirl-demos hand --task "
                             f"{recipe.videos.split('/')[1]} --out {data_root / 'demos'}`")
        render_robot_videos(recipe.env_id, videos.parent, episodes=robot_episodes, failures=robot_episodes // 5,
                            seed=seed)
    options = dict(recipe.options)
    if iterations is not None:
        options["iterations"] = iterations
    augment_enabled = options.pop("augment_enabled", True)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp, torch_threads(1):
        from reward_models.image.frames import ImageAugmentConfig

        path = Path(tmp) / f"{recipe.name}.safetensors"
        config = ImageTrainConfig(data=str(videos), output=str(path), method=recipe.method, seed=seed,
                                  augment=ImageAugmentConfig(enabled=augment_enabled), progress=progress,
                                  log_dir=str(Path(tmp) / "logs"), **{"eval_every": 250, **options})
        train(config)
        training = read_image_metadata(path)["training"]
        reward = ImageReward.load(path)
        robot = robot_image_curves(reward, recipe.env_id, episodes=check_episodes, seed=123)
        shutil.copy(path, out_dir / f"{recipe.name}.safetensors")
    record = {"name": recipe.name, "kind": "image", "method": recipe.method, "encoder": config.encoder,
              "pretrained_weights": None, "env_id": recipe.env_id, "data": recipe.videos,
              "augmentation": augment_enabled, "iterations": config.iterations, "seed": seed,
              "learning_rate": config.learning_rate,
              "training_seconds": training["seconds"], "iterations_per_second": training["iterations_per_second"],
              "final_loss": training["final_loss"],
              "heldout_demonstrations": {"kendall_tau": training["heldout_kendall_tau"],
                                         "cycle_consistency": training["heldout_cycle_consistency"],
                                         "stride": config.eval_stride, "history": training["heldout_history"]},
              "robot_expert_episodes": robot}
    (out_dir / f"{recipe.name}.json").write_text(json.dumps(record, indent=2) + "\n")
    plot_expert_curves(robot, recipe.name, out_dir / f"{recipe.name}_rewards.png")
    return record


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m graphirl_envs.rebuild_image_rewards",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=Path("data"), help="root of demos/ (hand sets) and robot/")
    parser.add_argument("--out", type=Path, default=PRETRAINED_DIR)
    parser.add_argument("--only", nargs="+", required=True, help="rewards to rebuild")
    parser.add_argument("--iterations", type=int, default=None, help="override the recipe's iterations")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    known = {r.name: r for r in recipes()}
    unknown = sorted(set(args.only) - set(known))
    if unknown:
        raise SystemExit(f"unknown image reward names {unknown}; known: {sorted(known)}")
    for name in args.only:
        record = build(known[name], args.data, args.out, args.seed, args.iterations)
        robot = record["robot_expert_episodes"].get("success", {})
        print(f"{name}: held-out tau {record['heldout_demonstrations']['kendall_tau']}, robot expert spearman "
              f"{robot.get('spearman_with_time_mean')}", flush=True)


if __name__ == "__main__":
    main()
