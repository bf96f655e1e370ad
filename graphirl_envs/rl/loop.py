"""The SAC training loop: :func:`train` (and the command's :func:`main`) builds SB3's SAC
on the training envs, evaluates every ``eval_every`` env steps on a separate env and
writes the run's files. stable-baselines3 and torch are imported on use, so the command's
``--help`` and argument errors work in the base install."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from tqdm import tqdm

from graphirl_envs.pretrained import spec_argument
from graphirl_envs.rl.envs import check_env_and_reward, make_env, make_training_venv
from graphirl_envs.rl.evaluation import evaluate, identity, write_video
from graphirl_envs.rl.options import SACArgs, check_args, parse_args, replay_buffer_size
from graphirl_envs.rl.outputs import (plot_curve, reward_used, run_folder, write_config, write_metrics,
                                      write_metrics_csv, wrote)
from graphirl_envs.rl.policy import save_policy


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


def train(args: SACArgs) -> dict:
    """Train SAC as ``args`` say; write the run's files to ``args.out`` and return its
    config, evaluations and speed. The caller's torch thread count is restored after."""
    check_args(args)
    check_env_and_reward(args)
    return _train_in_run_folder(args)


def _train_in_run_folder(args: SACArgs) -> dict:
    from reward_models.torch_threads import torch_threads

    with run_folder(Path(args.out)), torch_threads(args.torch_threads):
        return _train(args)


def _train(args: SACArgs) -> dict:
    from stable_baselines3.common.callbacks import BaseCallback

    # A checkpoint path is recorded absolute, so that config.json names the file trained
    # with from any directory (bench/probe_policy.py reloads it).
    args = dataclasses.replace(args, checkpoint=spec_argument(args.checkpoint))
    out = Path(args.out)
    eval_env = make_env(args)
    config = {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(args).items()}
    config["reward_used"] = reward_used(args, eval_env)
    write_config(out, config)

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
    model = build_sac(args, venv)
    rows: list[dict] = []
    start = time.perf_counter()

    def log_eval(steps: int) -> None:
        row = {"steps": steps, **evaluate(model, eval_env, args.eval_episodes, seed=1_000_000 + args.seed,
                                          prepare=prepare),
               "seconds": time.perf_counter() - start}
        rows.append(row)
        write_metrics(out, config, rows)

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
    write_metrics_csv(out, rows)
    plot_curve(rows, args, out / "learning_curve.png")
    save_policy(out / "policy.safetensors", model, args, venv if args.normalize_obs else None)
    if args.video_episodes > 0:
        write_video(model, args, out / "eval.mp4", prepare=prepare)
    venv.close()
    eval_env.close()
    return {"config": config, "evaluations": rows, "steps_per_second": model.num_timesteps / (time.perf_counter() - start)}


def main(argv: list[str] | None = None) -> None:
    """``graphirl train``: parse, train, print the final success rate and what was written."""
    args = parse_args(argv, check_env=True)
    result = _train_in_run_folder(args)
    last = result["evaluations"][-1]
    print(json.dumps({"final_success_rate": last["success_rate"], "steps": last["steps"],
                      "steps_per_second": round(result["steps_per_second"], 1)}, indent=2))
    print(wrote(Path(args.out), result["config"]))
