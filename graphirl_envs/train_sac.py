"""Train stable-baselines3 SAC on a GraphIRL env with the learned graph reward.

    python -m graphirl_envs.train_sac --env-id GraphIRL/XArmPush-v0 --total-steps 300000
    python -m graphirl_envs.train_sac --env-id GraphIRL/XArmReach-v0 --reward env     # the env's own reward
    python -m graphirl_envs.train_sac --policy multiview --total-steps 2000          # image policy

One readable file: the arguments are the dataclass below. Every ``eval_every`` env
steps the deterministic policy runs ``eval_episodes`` episodes on a separate env and
their success rate (``info["episode_success"]``, the paper's criterion; SweepToTop:
the final ``eval_score``) is logged. Writes to ``out``: ``metrics.json`` and
``metrics.csv`` (the learning curve), ``learning_curve.png``, ``eval.mp4`` (episodes
of the final policy), ``policy.safetensors`` (the actor's weights and, with
``--normalize-obs``, the state statistics; no pickle; :class:`SavedPolicy` runs a state
policy from it) and ``config.json``; an earlier run's files there are removed first, and
a second run on the same ``out`` meanwhile is refused.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reward_models.cli_args import add_arguments, arg, from_arguments

REWARDS = ("learned", "env", "image")
# The obs-normalisation entries of policy.safetensors (save_policy writes, SavedPolicy reads).
NORMALISATION_PREFIX = "obs_normalization."
MEAN_KEY, VAR_KEY = NORMALISATION_PREFIX + "mean", NORMALISATION_PREFIX + "var"
EPSILON_KEY, CLIP_KEY = "obs_normalization_epsilon", "obs_normalization_clip"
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


def make_env(args: SACArgs, render: bool = False, learned_reward: bool = True):
    """One env as SAC sees it; ``learned_reward=False`` leaves the reward to a vector wrapper."""
    import gymnasium as gym

    import graphirl_envs  # noqa: F401
    from graphirl_envs.wrappers import LearnedGraphReward

    kwargs = {"obs_mode": "state" if args.policy == "state" else "multiview"}
    if render:
        kwargs["render_mode"] = "rgb_array"
    env = gym.make(her_env_id(args.env_id) if args.her else args.env_id, **kwargs)
    if args.reward == "learned" and learned_reward:
        # On a goal env it also gives the learned compute_reward that HER relabels with.
        env = LearnedGraphReward(env, checkpoint=args.checkpoint, distance=args.distance)
    if args.reward == "image":  # rendered and scored in each env (one encoder call per env step)
        from graphirl_envs.image_wrappers import LearnedImageReward

        env = LearnedImageReward(env, checkpoint=args.checkpoint, distance=args.distance)
    return env


def her_env_id(env_id: str) -> str:
    """The goal env HER trains on for an xArm task's id (its goal id taken as it is)."""
    from graphirl_envs import XARM_GOAL_IDS

    goal_ids = {f"GraphIRL/{name}": goal for name, goal in XARM_GOAL_IDS.items()}
    if env_id in goal_ids.values():
        return env_id
    if env_id not in goal_ids:
        raise ValueError(f"her needs an xArm task, {sorted(goal_ids)} or their goal envs "
                         f"{sorted(goal_ids.values())}, got {env_id}")
    return goal_ids[env_id]


def make_training_venv(args: SACArgs):
    """``n_envs`` sub-envs in one process; the learned reward scores all of them in one
    encoder call per step; the monitor outside it records learned-reward returns."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    from graphirl_envs.sb3 import VecLearnedGraphReward

    if args.her:
        # HER recomputes rewards through each env's compute_reward, which needs the
        # learned reward inside the env: one encoder call per env step.
        return VecMonitor(DummyVecEnv([lambda: make_env(args) for _ in range(args.n_envs)]))
    venv = DummyVecEnv([lambda: make_env(args, learned_reward=False) for _ in range(args.n_envs)])
    if args.reward == "learned":
        venv = VecLearnedGraphReward(venv, checkpoint=args.checkpoint, distance=args.distance)
    return VecMonitor(venv)


class SavedPolicy:
    """The deterministic actor of a state-policy run's ``policy.safetensors``, run
    without stable-baselines3: ``SavedPolicy(path, env.action_space)(obs) -> action``.
    ``predict`` has SB3's signature, so :func:`evaluate` takes it as well.

    It rebuilds SB3's actor from the weights (ReLU layers ``latent_pi.*``, then ``mu``
    and tanh), applies the run's obs normalisation if it had one, and maps the squashed
    action onto the action space's bounds, as SB3 does, with the same float32 torch ops
    on a batch of one as SB3's ``predict``: contacts amplify any rounding difference,
    and this way a run's final evaluation replays exactly (the tests check it).
    """

    def __init__(self, path: str | Path, action_space):
        import torch
        from safetensors import safe_open

        with safe_open(str(path), "pt") as fh:
            tensors = {k: fh.get_tensor(k) for k in fh.keys()}
            metadata = fh.metadata() or {}
        others = sorted(k for k in tensors if not k.startswith(("latent_pi.", "mu.", "log_std.", NORMALISATION_PREFIX)))
        if others:
            raise ValueError(f"{path}: not a state policy's actor (unexpected tensors {others[:4]}); "
                             f"SavedPolicy runs --policy state runs only")
        if metadata.get("her") == "True":  # its input is a goal dict, not a state vector
            raise ValueError(f"{path}: a --her run's actor (dict observations); SavedPolicy runs state-vector "
                             f"policies only: load the run with stable-baselines3 instead")
        layers = sorted({int(k.split(".")[1]) for k in tensors if k.startswith("latent_pi.")})
        needed = [f"latent_pi.{i}.{p}" for i in layers for p in ("weight", "bias")] + ["mu.weight", "mu.bias"]
        missing = [k for k in needed if k not in tensors]
        if missing:
            raise ValueError(f"{path}: not a whole actor (missing tensors {missing[:4]})")
        # Fresh copies: safetensors hands out views at any offset into the file's buffer, and
        # CPU BLAS kernels can round differently on weights not aligned as torch allocates
        # them (1 ulp in an action on an AMD EPYC, against SB3's own parameters).
        def weight(name: str) -> torch.Tensor:
            return tensors[name].to(torch.float32, copy=True)

        self.layers = [(weight(f"latent_pi.{i}.weight"), weight(f"latent_pi.{i}.bias")) for i in layers]
        self.layers.append((weight("mu.weight"), weight("mu.bias")))
        self.env_id = metadata.get("env_id", "an unrecorded env")
        self.obs_size = int(self.layers[0][0].shape[1])
        self.normalisation = None
        if MEAN_KEY in tensors:
            try:
                epsilon, clip = float(metadata[EPSILON_KEY]), float(metadata[CLIP_KEY])
            except (KeyError, ValueError):
                raise ValueError(f"{path}: obs normalisation statistics without a valid epsilon and clip in its "
                                 f"metadata") from None
            mean, var = tensors[MEAN_KEY].numpy(), tensors.get(VAR_KEY)
            if var is None or mean.shape != (self.obs_size,) or tuple(var.shape) != (self.obs_size,):
                raise ValueError(f"{path}: obs normalisation statistics of shapes {tuple(mean.shape)} and "
                                 f"{None if var is None else tuple(var.shape)} for an actor of {self.obs_size} inputs")
            self.normalisation = (mean, var.numpy(), epsilon, clip)
        self.low, self.high = np.asarray(action_space.low), np.asarray(action_space.high)
        if self.layers[-1][0].shape[0] != self.low.size:
            raise ValueError(f"{path}: the actor has {self.layers[-1][0].shape[0]} action outputs, "
                             f"the action space {action_space} has {self.low.size}")

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        import torch

        x = np.asarray(obs, dtype=np.float64)
        if x.shape != (self.obs_size,):
            raise ValueError(f"observation of shape {x.shape}; this policy (of {self.env_id}) takes one state "
                             f"vector of shape ({self.obs_size},)")
        if self.normalisation is not None:
            mean, var, epsilon, clip = self.normalisation
            x = np.clip((x - mean) / np.sqrt(var + epsilon), -clip, clip)
        with torch.no_grad():
            h = torch.as_tensor(x, dtype=torch.float32).reshape(1, -1)
            for weight, bias in self.layers[:-1]:
                h = torch.relu(torch.nn.functional.linear(h, weight, bias))
            squashed = torch.tanh(torch.nn.functional.linear(h, *self.layers[-1]))[0].numpy()
        return (self.low + 0.5 * (squashed + 1.0) * (self.high - self.low)).astype(np.float32)

    def predict(self, obs, deterministic: bool = True):
        return self(obs), None


def save_policy(path: Path, model, args: SACArgs, normalisation=None) -> None:
    """Write the file :class:`SavedPolicy` reads: the actor's weights and, from a
    VecNormalize ``normalisation``, its observation statistics."""
    import torch
    from safetensors.torch import save_file

    actor = {k: v.detach().cpu().contiguous() for k, v in model.policy.actor.state_dict().items()}
    metadata = {"env_id": args.env_id, "reward": args.reward, "policy": args.policy, "her": str(args.her)}
    if normalisation is not None:
        # The policy's input is (obs - mean) / sqrt(var + epsilon), clipped to +-clip_obs.
        actor[MEAN_KEY] = torch.as_tensor(normalisation.obs_rms.mean, dtype=torch.float64)
        actor[VAR_KEY] = torch.as_tensor(normalisation.obs_rms.var, dtype=torch.float64)
        metadata.update({EPSILON_KEY: str(normalisation.epsilon), CLIP_KEY: str(normalisation.clip_obs)})
    save_file(actor, str(path), metadata=metadata)
    os.chmod(path, 0o644)  # safetensors writes it owner-only; the run's other files are readable by all


def episode_score(info: dict) -> float:
    """Success of a finished episode: the sticky flag, or SweepToTop's final score."""
    if "eval_score" in info:
        return float(info["eval_score"])
    return float(info.get("episode_success", info.get("is_success", False)))


def identity(obs):
    return obs


def evaluate(model, env, episodes: int, seed: int, prepare=identity) -> dict:
    """Deterministic episodes; ``prepare`` maps the env's observation to the policy's
    input (the training obs normalisation)."""
    scores, learned, env_returns = [], [], []
    for episode in range(episodes):
        obs, info = env.reset(seed=seed + episode)
        done, total, total_env = False, 0.0, 0.0
        while not done:
            action, _ = model.predict(prepare(obs), deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total += reward
            total_env += info.get("env_reward", reward)
            done = terminated or truncated
        scores.append(episode_score(info))
        learned.append(total)
        env_returns.append(total_env)
    return {"success_rate": float(np.mean(scores)), "return": float(np.mean(learned)),
            "env_return": float(np.mean(env_returns))}


def write_video(model, args: SACArgs, path: Path, prepare=identity) -> None:
    from graphirl_envs.video import Mp4Writer

    env = make_env(args, render=True)
    video = Mp4Writer(path, env.metadata.get("render_fps", 25))
    try:
        for episode in range(args.video_episodes):
            obs, _ = env.reset(seed=10_000 + episode)
            done = False
            while True:
                video.write(env.render())
                if done:
                    break
                action, _ = model.predict(prepare(obs), deterministic=True)
                obs, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
    finally:
        video.close()
        env.close()


def plot_curve(rows: list[dict], args: SACArgs, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
    ax.plot([r["steps"] for r in rows], [r["success_rate"] for r in rows], marker="o")
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"success rate ({args.eval_episodes} episodes)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"SAC on {args.env_id.split('/')[-1]}, {args.reward} reward", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def train(args: SACArgs) -> dict:
    """Train SAC as ``args`` say; write the run's files to ``args.out`` and return its
    config, evaluations and speed. The caller's torch thread count is restored after."""
    check_args(args)
    check_env_and_reward(args)
    return _train_in_run_folder(args)


def _train_in_run_folder(args: SACArgs) -> dict:
    from reward_models.torch_threads import torch_threads

    with _run_folder(Path(args.out)), torch_threads(args.torch_threads):
        return _train(args)


def check_env_and_reward(args: SACArgs) -> None:
    """Make the env once as SAC will see it: an unknown env id or checkpoint, a reward for
    another task or HER on another env fail here, before an earlier run's files in
    ``out`` are removed."""
    make_env(args).close()


RUN_FILES = ("config.json", "metrics.json", "metrics.csv", "learning_curve.png", "eval.mp4", "policy.safetensors")


@contextlib.contextmanager
def _run_folder(out: Path):
    """Hold ``out`` for one run: a second run started on it meanwhile is refused, and an
    earlier run's files are removed first, so that none is read beside this run's
    (a policy of another task under this run's config.json, say) if it stops early."""
    from filelock import FileLock, Timeout

    out.mkdir(parents=True, exist_ok=True)
    lock = FileLock(out / ".train_sac.lock")
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise RuntimeError(f"another SAC run is writing to {out}; give this one another --out") from None
    try:
        for name in RUN_FILES:
            (out / name).unlink(missing_ok=True)
        yield
    finally:
        lock.release()


def check_args(args: SACArgs) -> None:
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
    if args.reward == "image" and args.her:
        raise ValueError("her relabels with the env's compute_reward, which an image reward does not have: "
                         "use reward='learned' or 'env' with her")
    if args.reward == "env" and (args.checkpoint is not None or args.distance is not None):
        raise ValueError(f"checkpoint and distance choose the learned reward, but reward={args.reward!r} "
                         f"(got checkpoint={args.checkpoint!r}, distance={args.distance!r})")
    from reward_models.checkpoint import DISTANCES

    if args.distance is not None and args.distance not in DISTANCES:
        raise ValueError(f"distance must be one of {DISTANCES} (or None for the checkpoint's), got {args.distance!r}")
    if args.policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {args.policy!r}")
    if args.her and (args.policy != "state" or args.n_steps != 1):
        raise ValueError(f"her needs policy='state' and n_steps=1 (SB3's HER buffer has no n-step returns), "
                         f"got policy={args.policy!r}, n_steps={args.n_steps}")
    if not args.her and args.env_id.endswith("Goal-v0"):
        from graphirl_envs import XARM_GOAL_IDS

        if args.env_id in XARM_GOAL_IDS.values():
            raise ValueError(f"{args.env_id} is a goal env (dict observations, for HER): add --her")
    if args.her:
        import gymnasium as gym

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


def build_sac(args: SACArgs, venv):
    """SB3 SAC with the run's settings on ``venv``, logging nowhere."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import Logger

    her = {}
    if args.her:
        from stable_baselines3 import HerReplayBuffer

        her = {"replay_buffer_class": HerReplayBuffer,
               "replay_buffer_kwargs": {"n_sampled_goal": 4, "goal_selection_strategy": "future",
                                        "copy_info_dict": True}}
    model = SAC(
        "MlpPolicy" if args.policy == "state" and not args.her else "MultiInputPolicy",
        venv,
        learning_rate=args.learning_rate,
        buffer_size=replay_buffer_size(args.buffer_size, args.policy),
        learning_starts=args.learning_starts,
        batch_size=args.batch_size,
        tau=args.tau,
        gamma=args.gamma,
        n_steps=args.n_steps,
        train_freq=1,
        gradient_steps=args.gradient_steps,
        policy_kwargs={"net_arch": list(args.net_arch)},
        seed=args.seed,
        verbose=0,
        **her,
    )
    # A logger with no outputs: SB3's default one makes an empty SB3-<date> folder in the
    # temp directory for every run.
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def _train(args: SACArgs) -> dict:
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    from graphirl_envs.pretrained import spec_argument

    # A checkpoint path is recorded absolute, so that config.json names the file trained
    # with from any directory (bench/probe_policy.py reloads it).
    args = dataclasses.replace(args, checkpoint=spec_argument(args.checkpoint))
    out = Path(args.out)
    config = {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(args).items()}
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")

    venv = make_training_venv(args)
    prepare = identity
    if args.normalize_obs:
        from stable_baselines3.common.vec_env import VecNormalize

        # epsilon 1e-4: a std floor of 0.01 (1 cm for positions), so entries that barely
        # move (the TCP's height, the resting cube's) are not blown up from simulator
        # jitter into unit noise.
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False, gamma=args.gamma, epsilon=1e-4)
        prepare = venv.normalize_obs  # the running statistics, not updated by evaluation
    venv.seed(args.seed)
    eval_env = make_env(args)
    model = build_sac(args, venv)
    rows: list[dict] = []
    start = time.perf_counter()

    def log_eval(steps: int) -> None:
        row = {"steps": steps, **evaluate(model, eval_env, args.eval_episodes, seed=1_000_000 + args.seed,
                                          prepare=prepare),
               "seconds": time.perf_counter() - start}
        rows.append(row)
        (out / "metrics.json").write_text(json.dumps({"config": config, "evaluations": rows}, indent=2) + "\n")

    class Progress(BaseCallback):
        def __init__(self):
            super().__init__()
            self.bar = tqdm(total=args.total_steps, disable=not args.progress, unit="step", desc=args.env_id)
            self.next_eval = args.eval_every

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            # The last evaluation runs after learn() returns: SB3 takes one more
            # gradient step after the final env step, and the saved policy is that one.
            if args.total_steps > self.num_timesteps >= self.next_eval:
                log_eval(self.num_timesteps)
                last = rows[-1]
                self.bar.set_postfix(success=f"{last['success_rate']:.2f}")
                while self.next_eval <= self.num_timesteps:  # eval_every may be below n_envs
                    self.next_eval += args.eval_every
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    log_eval(0)
    model.learn(args.total_steps, callback=Progress())
    if rows[-1]["steps"] < model.num_timesteps:
        log_eval(model.num_timesteps)
    with (out / "metrics.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    plot_curve(rows, args, out / "learning_curve.png")
    save_policy(out / "policy.safetensors", model, args, venv if args.normalize_obs else None)
    if args.video_episodes > 0:
        write_video(model, args, out / "eval.mp4", prepare=prepare)
    venv.close()
    eval_env.close()
    return {"config": config, "evaluations": rows, "steps_per_second": model.num_timesteps / (time.perf_counter() - start)}


def parse_args(argv: list[str] | None = None, check_env: bool = False) -> SACArgs:
    """The command line as ``SACArgs``; values ``check_args`` refuses (and with
    ``check_env``, an env or reward that cannot be made) are usage errors."""
    import gymnasium as gym

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_arguments(parser, SACArgs)
    args = from_arguments(SACArgs, parser.parse_args(argv))
    try:
        check_args(args)
        if check_env:
            check_env_and_reward(args)
    except (ValueError, OSError, gym.error.Error) as exc:  # an unknown id or checkpoint, said as argparse says its own
        from graphirl_envs.wrappers import RewardMismatchError

        default_env = SACArgs.__dataclass_fields__["env_id"].default
        if isinstance(exc, RewardMismatchError) and args.env_id == default_env:  # --env-id forgotten, perhaps
            exc = RewardMismatchError(f"{exc} (--env-id is {default_env} unless given)")
        parser.error(str(exc))
    return args


def main(argv: list[str] | None = None) -> None:
    result = _train_in_run_folder(parse_args(argv, check_env=True))
    last = result["evaluations"][-1]
    print(json.dumps({"final_success_rate": last["success_rate"], "steps": last["steps"],
                      "steps_per_second": round(result["steps_per_second"], 1)}, indent=2))


if __name__ == "__main__":
    main()
