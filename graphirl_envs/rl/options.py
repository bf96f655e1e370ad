"""The options of a SAC run (:class:`SACArgs`), their checks and the command line."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym

from graphirl_envs import LEARNED_REWARD_IDS, XARM_GOAL_IDS
from graphirl_envs.rl.envs import check_env_and_reward, her_env_id
from graphirl_envs.wrappers import RewardMismatchError
from reward_models.checkpoint import DISTANCES
from reward_models.cli_args import add_arguments, arg, from_arguments

DESCRIPTION = "Train stable-baselines3 SAC on a GraphIRL env with the learned graph reward."
REWARDS = ("learned", "env", "image")
POLICIES = ("state", "multiview")


@dataclass
class SACArgs:
    env_id: str = arg("GraphIRL/XArmReach-v0", "registered env id")
    reward: str = arg("learned", "'learned': the GraphIRL reward (LearnedGraphReward); 'env': the env's own reward; "
                      "'image': a pixel baseline (LearnedImageReward, --checkpoint an image reward)",
                      choices=REWARDS)
    checkpoint: str | None = arg(None, "learned reward: a shipped name or a path; "
                                       "none given: the package's reward for this task")
    distance: str | None = arg(None, "learned reward distance form, 'l2' or 'squared'; "
                                     "none given: the checkpoint's default")
    policy: str = arg("state", "'state': MLP on the state vector; "
                      "'multiview': CNN on both camera images (+ boxes, state)", choices=POLICIES)
    total_steps: int = arg(50_000, "env steps (all sub-envs together)")
    n_envs: int = arg(4, "parallel sub-envs (one process); one gradient step per vector step")
    seed: int = arg(0, "seed of SAC, the training envs and the evaluation envs")
    eval_every: int = arg(10_000, "env steps between evaluations")
    eval_episodes: int = arg(50, "episodes per evaluation (the paper's 50)")
    learning_starts: int = arg(2_000, "env steps of random actions before the first gradient step")
    batch_size: int = arg(256, "replay minibatch size")
    buffer_size: int | None = arg(None, "replay buffer size; none given: 300,000 for the state policy, "
                                        "20,000 for images (about 1.7 GB)")
    learning_rate: float = arg(3e-4, "Adam learning rate of actor, critics and entropy coefficient")
    # A short horizon: xArm episodes are 50 steps, SweepToTop's 50 (LongStick) or 100.
    gamma: float = arg(0.95, "discount factor")
    tau: float = arg(0.005, "target network update rate")
    n_steps: int = arg(1, "n-step returns in the replay buffer (1: plain one-step TD targets)")
    her: bool = arg(False, "hindsight experience replay (xArm tasks, state policy, one-step targets) on the task's "
                    "goal env (GraphIRL/XArmPush-v0: GraphIRL/XArmPushGoal-v0): each transition is also replayed "
                    "with the goal moved to where the gripper, cube or peg went later, its reward recomputed "
                    "(the learned one from the transition's boxes with the goal's boxes moved)")
    gradient_steps: int = arg(1, "gradient steps per vector step (n_envs env steps)")
    normalize_obs: bool = arg(False, "state policy: scale each state entry by running mean and std (SB3's VecNormalize); "
                              "the statistics are saved with the policy")
    net_arch: tuple[int, ...] = arg((256, 256), "hidden layer widths of actor and critics")
    video_episodes: int = arg(3, "episodes of the final policy in eval.mp4 (0: no video)")
    # One thread is faster than two for these small networks.
    torch_threads: int = arg(1, "torch threads")
    out: Path = arg(help="output folder", factory=lambda: Path("runs/sac"))
    progress: bool = arg(True, "show a progress bar")


def replay_buffer_size(buffer_size: int | None, policy: str) -> int:
    if buffer_size is not None:
        return buffer_size
    return 300_000 if policy == "state" else 20_000


def check_args(args: SACArgs) -> None:
    """Refuse option values and combinations SAC cannot run, naming the option."""
    for name in ("total_steps", "n_envs", "eval_every", "eval_episodes", "batch_size", "gradient_steps",
                 "n_steps", "torch_threads"):
        if getattr(args, name) < 1:
            raise ValueError(f"{name} must be at least 1, got {getattr(args, name)}")
    if args.video_episodes < 0 or args.learning_starts < 0:
        raise ValueError(f"video_episodes and learning_starts must be >= 0, got {args.video_episodes}, "
                         f"{args.learning_starts}")
    if not 0 <= args.seed < 2**32:
        raise ValueError(f"seed must be from 0 to 2**32 - 1 (SB3 seeds numpy's legacy generator), got {args.seed}")
    if not (math.isfinite(args.learning_rate) and args.learning_rate > 0):
        raise ValueError(f"learning_rate must be a finite number > 0, got {args.learning_rate}")
    for name in ("gamma", "tau"):
        if not 0 < getattr(args, name) <= 1:  # False for NaN as well
            raise ValueError(f"{name} must be in (0, 1], got {getattr(args, name)}")
    if not args.net_arch or any(width < 1 for width in args.net_arch):
        raise ValueError(f"net_arch needs one or more widths of at least 1, got {list(args.net_arch)}")
    if args.buffer_size is not None and args.buffer_size < 1:
        raise ValueError(f"buffer_size must be at least 1 (or None for the default), got {args.buffer_size}")
    if args.reward not in REWARDS:
        raise ValueError(f"reward must be one of {REWARDS}, got {args.reward!r}")
    if args.env_id in LEARNED_REWARD_IDS:
        base = gym.spec(args.env_id).kwargs["base_id"]
        raise ValueError(f"{args.env_id} has the learned reward built in, which graphirl adds itself (one batched "
                         f"call for all sub-envs): give its base env, --env-id {base} (--checkpoint chooses "
                         f"another reward, --reward env the env's own)")
    if args.reward == "image" and args.her:
        raise ValueError("her relabels with the env's compute_reward, which an image reward does not have: "
                         "use reward='learned' or 'env' with her")
    if args.reward == "env" and (args.checkpoint is not None or args.distance is not None):
        raise ValueError(f"checkpoint and distance choose the learned reward, but reward={args.reward!r} "
                         f"(got checkpoint={args.checkpoint!r}, distance={args.distance!r})")
    if args.distance is not None and args.distance not in DISTANCES:
        raise ValueError(f"distance must be one of {DISTANCES} (or None for the checkpoint's), got {args.distance!r}")
    if args.policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {args.policy!r}")
    if args.her and (args.policy != "state" or args.n_steps != 1):
        raise ValueError(f"her needs policy='state' and n_steps=1 (SB3's HER buffer has no n-step returns), "
                         f"got policy={args.policy!r}, n_steps={args.n_steps}")
    if not args.her and args.env_id in XARM_GOAL_IDS.values():
        raise ValueError(f"{args.env_id} is a goal env (dict observations, for HER): add --her")
    if args.her:
        spec = gym.spec(her_env_id(args.env_id))
        episode = spec.max_episode_steps or 0
        if args.learning_starts < episode:
            # SB3's HER buffer samples whole episodes: it would fail once training starts.
            raise ValueError(f"her needs learning_starts of at least one episode ({episode} steps of "
                             f"{args.env_id}), got {args.learning_starts}")
    if args.n_steps > 1 and args.policy != "state":
        raise ValueError(f"n_steps > 1 needs policy='state' (SB3 has no n-step returns for dict observations), "
                         f"got policy={args.policy!r}, n_steps={args.n_steps}")
    if args.normalize_obs and (args.policy != "state" or args.her):
        # Images must not be standardised, and HER recomputes rewards from the stored
        # (here: scaled) goals.
        raise ValueError(f"normalize_obs needs policy='state' without her, got policy={args.policy!r}, her={args.her}")


def parse_args(argv: list[str] | None = None, check_env: bool = False) -> SACArgs:
    """The command line as ``SACArgs``; values ``check_args`` refuses (and with
    ``check_env``, an env or reward that cannot be made) are usage errors."""
    parser = argparse.ArgumentParser(description=DESCRIPTION)
    add_arguments(parser, SACArgs)
    args = from_arguments(SACArgs, parser.parse_args(argv))
    try:
        check_args(args)
        if check_env:
            check_env_and_reward(args)
    except (ValueError, OSError, gym.error.Error) as exc:  # an unknown id or checkpoint, said as argparse says its own
        default_env = SACArgs.__dataclass_fields__["env_id"].default
        if isinstance(exc, RewardMismatchError) and args.env_id == default_env:  # --env-id forgotten, perhaps
            exc = RewardMismatchError(f"{exc} (--env-id is {default_env} unless given)")
        parser.error(str(exc))
    return args
