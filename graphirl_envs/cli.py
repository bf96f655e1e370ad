"""The ``graphirl`` command.

``graphirl`` / ``graphirl train [options]``: train SAC with the shipped learned graph
reward (:mod:`graphirl_envs.rl`; default: XArmReach, 50,000 steps, results in
``runs/sac``). ``graphirl rollout``: roll out the scripted expert on a task and write
a video of the episode and a picture of both camera views with the graph boxes drawn.
``graphirl grid``: SAC for every task x reward x seed as Ray tasks, on this machine or a
Ray cluster (:mod:`graphirl_envs.rl.grid`; ``graphirl grid --help``; needs the ``grid`` extra).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from reward_models.extras import command

DEFAULT_ENV = "GraphIRL/XArmPush-v0"


def views_with_boxes(env, size: int) -> np.ndarray:
    """The camera views of the current state side by side, each view the graph's boxes
    are defined in with its nodes' boxes drawn (PegInBox: also its side camera)."""
    from graphirl_envs.geometry import draw_boxes

    task = env.unwrapped
    views = task.camera_views(size)
    graph_cameras = getattr(task, "graph_cameras", None)  # xArm; SweepToTop's boxes are all in its first view
    if graph_cameras is None:
        node_cameras = {name: next(iter(views)) for name in task.node_names}
    else:
        node_cameras = task.node_cameras
        views.update(task.camera_views(size, tuple(c for c in graph_cameras if c not in views)))
    boxes, visible = task.node_boxes()
    for camera in set(node_cameras.values()):
        nodes = [i for i, name in enumerate(task.node_names) if node_cameras[name] == camera]
        views[camera] = draw_boxes(views[camera], boxes[nodes], [task.node_names[i] for i in nodes], visible[nodes],
                                   thickness=2)
    return np.concatenate(list(views.values()), axis=1)


def rollout(env_id: str, out_dir: Path, seed: int, picture_size: int) -> dict:
    """Run one expert episode; write ``episode.mp4``, ``views.png`` and ``summary.json``."""
    import cv2
    import gymnasium as gym

    import graphirl_envs  # noqa: F401  (registers the envs)
    from graphirl_envs.experts import make_expert
    from graphirl_envs.video import Mp4Writer

    # State observations: the video and the picture are rendered on their own.
    env = gym.make(env_id, obs_mode="state", render_mode="rgb_array")
    expert = make_expert(env, seed=seed)
    obs, info = env.reset(seed=seed)
    expert.reset()
    views_with_boxes(env, picture_size)  # the env checks the size before anything is written
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in ("episode.mp4", "views.png", "summary.json"):  # none of an earlier rollout's beside this one's
        (out_dir / name).unlink(missing_ok=True)
    frame = env.render()
    video_path = out_dir / "episode.mp4"
    video = Mp4Writer(video_path, env.metadata.get("render_fps", 25))
    # The picture: a third of the way in, or the last frame of a shorter episode.
    picture_at = (env.spec.max_episode_steps or 150) // 3
    picture, picture_step = None, None
    total_reward, steps = 0.0, 0
    terminated = truncated = False
    try:
        while not (terminated or truncated):
            video.write(frame)
            if steps == picture_at:
                picture = views_with_boxes(env, picture_size)
                picture_step = steps
            obs, reward, terminated, truncated, info = env.step(expert.act())
            total_reward += reward
            steps += 1
            frame = env.render()
        video.write(frame)
        if picture is None:
            picture, picture_step = views_with_boxes(env, picture_size), steps
    finally:
        video.close()
        env.close()
    picture_path = out_dir / "views.png"
    cv2.imwrite(str(picture_path), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    summary = {
        "env_id": env_id,
        "seed": seed,
        "steps": steps,
        "return": total_reward,
        "success": bool(info.get("episode_success", info.get("is_success", False))),
        "video": str(video_path),
        "picture": str(picture_path),
        "picture_step": picture_step,
    }
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _int_in(low: int, high: int):
    """An argparse type: an integer from ``low`` to ``high``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be from {low} to {high}, got {value}")
        return value

    return parse


@command("graphirl")
def main(argv: list[str] | None = None) -> None:
    import sys

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in ("train", "rollout", "grid", "-h", "--help"):
        argv = ["train", *argv]  # the main job: SAC on the learned reward
    if argv[0] in ("-h", "--help"):
        plain = re.sub(r":\w+:`([^`]+)`", r"\1", __doc__).replace("``", "")  # the docstring without its markup
        print(plain + "\n`graphirl train --help` and `graphirl rollout --help` list the options.")
        return
    if argv[0] == "train":
        from graphirl_envs.rl.loop import main as train_main

        train_main(argv[1:])
        return
    if argv[0] == "grid":
        from graphirl_envs.rl.grid import main as grid_main

        grid_main(argv[1:])
        return
    parser = argparse.ArgumentParser(prog="graphirl rollout", description="roll out the scripted expert")
    parser.add_argument("--env-id", default=DEFAULT_ENV, help=f"registered env id (default {DEFAULT_ENV})")
    parser.add_argument("--out", type=Path, default=Path("outputs/rollout"),
                        help="output directory (default outputs/rollout)")
    parser.add_argument("--seed", type=_int_in(0, 2**63 - 1), default=0, help="the episode's reset seed (default 0)")
    parser.add_argument("--picture-size", type=_int_in(1, 4096), default=336,
                        help="size of each view in views.png (xArm: 16 to 640 pixels, SweepToTop: 8 to 2048)")
    from reward_models.cli_args import add_renamed_option, unwritable

    add_renamed_option(parser, "--env", "--env-id", "env_id")
    if "--env" in argv and "--env-id" in argv:
        parser.error("--env is the old spelling of --env-id: give one of them")
    args = parser.parse_args(argv[1:])
    import gymnasium as gym

    if not args.env_id.startswith("GraphIRL/"):
        parser.error(f"--env-id must be one of this package's envs (GraphIRL/...), got {args.env_id!r}")
    problem = unwritable(args.out, folder=True)
    if problem:
        parser.error(f"--out: {problem}")
    try:
        summary = rollout(args.env_id, args.out, args.seed, args.picture_size)
    except (ValueError, gym.error.Error) as exc:  # what the env refuses (a picture size), an unknown id
        parser.error(str(exc))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
