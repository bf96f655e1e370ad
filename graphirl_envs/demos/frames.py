"""Rendered videos for the image rewards (XIRL, TCN, LIFS), which learn from pixels.

    python -m graphirl_envs.demos.frames robot --env-id GraphIRL/XArmReach-v0 --episodes 100 --out data/robot/reach
    python -m graphirl_envs.demos.frames sweep --data data/demos

``robot``: the env's own scripted expert, its third-person view rendered every step
(the same-domain control of the image baselines). Layout: ``<out>/videos/<id>.mp4``,
and ``<out>/failures/videos/<id>.mp4`` for episodes of a heavily perturbed expert that
failed. ``sweep``: the SweepToTop demonstration sets hold boxes only; this replays each
recorded episode (its seed and expert noise, checked against the stored boxes) and
writes its allocentric frames to ``videos/<id>.mp4`` beside ``boxes/``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from graphirl_envs.video import write_mp4

FPS = 25.0


def rollout_frames(env, expert, seed: int, camera, hold: int = 5) -> tuple[list[np.ndarray], list[dict]]:
    """Frames and infos of one expert episode from ``reset(seed)``, ending ``hold``
    steps after the task is first done, as :func:`graphirl_envs.experts.expert_episode`."""
    from graphirl_envs.experts import task_done

    _, info = env.reset(seed=seed)
    expert.reset()
    frames, infos = [camera()], [info]
    done_at = None
    for step in range(10**6):
        _, _, terminated, truncated, info = env.step(expert.act())
        frames.append(camera())
        infos.append(info)
        if done_at is None and task_done(info):
            done_at = step
        if terminated or truncated or (done_at is not None and step >= done_at + hold):
            break
    return frames, infos


def render_robot_videos(env_id: str, out: str | Path, episodes: int, failures: int = 0, seed: int = 0,
                        size: int = 112, noise: float = 0.1, failure_noise: float = 2.0) -> dict:
    """``episodes`` successful scripted-expert episodes of ``env_id`` (action noise
    ``noise``) and up to ``failures`` failed ones (noise ``failure_noise``), rendered
    through the image reward's camera at ``size``."""
    import gymnasium as gym
    from tqdm.auto import tqdm

    from graphirl_envs.experts import make_expert, task_done
    from graphirl_envs.image_wrappers import RewardCamera

    out = Path(out)
    if (out / "videos").exists():
        raise FileExistsError(f"{out / 'videos'} exists; remove it or choose another --out")
    env = gym.make(env_id, obs_mode="state")
    camera = RewardCamera(env.unwrapped, size)
    kept = {"success": 0, "failure": 0}
    attempt = 0
    name = env_id.split("/")[-1].split("-")[0]
    with tqdm(total=episodes + failures, desc=name, unit="video") as bar:
        while (kept["success"] < episodes or kept["failure"] < failures) and attempt < 20 * (episodes + failures):
            wants_failure = kept["success"] >= episodes
            episode_seed = seed + attempt
            expert = make_expert(env, noise_scale=failure_noise if wants_failure else noise, seed=episode_seed)
            frames, infos = rollout_frames(env, expert, episode_seed, camera)
            attempt += 1
            kind = "success" if task_done(infos[-1]) else "failure"
            if kept[kind] >= (episodes if kind == "success" else failures):
                continue
            folder = out / "videos" if kind == "success" else out / "failures" / "videos"
            write_mp4(folder / f"{name}_{attempt - 1:05d}.mp4", frames, FPS, codec="mp4v")
            kept[kind] += 1
            bar.update(1)
    env.close()
    manifest = {"env_id": env_id, "episodes": kept["success"], "failures": kept["failure"], "attempts": attempt,
                "seed": seed, "size": size, "noise": noise, "failure_noise": failure_noise}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def render_sweep_set_videos(set_folder: str | Path, size: int = 112) -> int:
    """Write ``videos/<id>.mp4`` for every recorded episode of one SweepToTop set folder
    (``<demos>/sweep/<Variant>/<Embodiment>``, its ``failures/`` too); return how many."""
    import gymnasium as gym

    from graphirl_envs.image_wrappers import RewardCamera
    from graphirl_envs.sweep.expert import SweepToTopExpert
    from reward_models.data import load_video

    set_folder = Path(set_folder)
    written = 0
    envs: dict[str, gym.Env] = {}
    for boxes_dir in (set_folder / "boxes", set_folder / "failures" / "boxes"):
        for path in sorted(boxes_dir.glob("*.npz")):
            target = boxes_dir.parent / "videos" / f"{path.stem}.mp4"
            if target.exists():
                continue
            video = load_video(path)
            env_id, seed = video.extra["env_id"], int(video.extra["seed"])
            env = envs.get(env_id) or envs.setdefault(env_id, gym.make(env_id, obs_mode="state"))
            camera = RewardCamera(env.unwrapped, size)
            for noise in (0.0, 0.6):  # the set's two expert settings (generate_sweep_dataset)
                frames, boxes = _replay_sweep(env, SweepToTopExpert.as_recorded(env, noise_scale=noise, seed=seed),
                                              seed, camera, video.num_frames)
                if boxes.shape == video.boxes.shape and np.allclose(boxes, video.boxes, atol=1e-6):
                    break
            else:
                raise RuntimeError(f"{path}: replaying seed {seed} does not reproduce the stored boxes")
            write_mp4(target, frames, FPS, codec="mp4v")
            written += 1
    for env in envs.values():
        env.close()
    return written


def _replay_sweep(env, expert, seed: int, camera, num_frames: int) -> tuple[list[np.ndarray], np.ndarray]:
    _, info = env.reset(seed=seed)
    expert.reset()
    frames, boxes = [camera()], [info["boxes"]]
    while len(frames) < num_frames:
        _, _, terminated, truncated, info = env.step(expert.act())
        frames.append(camera())
        boxes.append(info["boxes"])
        if terminated or truncated:
            break
    return frames, np.array(boxes)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m graphirl_envs.demos.frames", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    robot = commands.add_parser("robot", help="rendered scripted-expert episodes of one env")
    robot.add_argument("--env-id", required=True)
    robot.add_argument("--episodes", type=int, default=100)
    robot.add_argument("--failures", type=int, default=0)
    robot.add_argument("--seed", type=int, default=0)
    robot.add_argument("--size", type=int, default=112)
    robot.add_argument("--noise", type=float, default=0.1, help="expert action noise of the successes")
    robot.add_argument("--out", type=Path, required=True)
    sweep = commands.add_parser("sweep", help="frames for the SweepToTop sets under a demonstrations root")
    sweep.add_argument("--data", type=Path, default=Path("data/demos"))
    sweep.add_argument("--size", type=int, default=112)
    args = parser.parse_args(argv)
    if args.command == "robot":
        print(json.dumps(render_robot_videos(args.env_id, args.out, args.episodes, args.failures, args.seed,
                                             args.size, args.noise)))
        return 0
    folders = sorted(p for p in (args.data / "sweep").glob("*/*") if (p / "boxes").is_dir())
    if not folders:
        print(f"no SweepToTop sets under {args.data / 'sweep'}", file=sys.stderr)
        return 2
    for folder in folders:
        print(f"{folder}: {render_sweep_set_videos(folder, args.size)} videos written", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
