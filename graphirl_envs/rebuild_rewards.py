"""Rebuild every shipped reward from scratch, with one command.

    graphirl-rebuild-rewards                 # demonstrations (if missing), training, evaluation
    graphirl-rebuild-rewards --only xarm_push --iterations 2000 --data /tmp/demos

(``python -m graphirl_envs.pretrained`` is the same command.) For each shipped reward
(see :mod:`reward_models.shipped` and :mod:`graphirl_envs.pretrained`) this trains the encoder
with the paper's hyperparameters (the SweepToTop graph rewards: lr 1e-4 for 4,000
iterations, see :func:`recipes`) on its demonstrations, evaluates it and writes, into
``reward_models/pretrained/``:

- ``<name>.safetensors``: the checkpoint;
- ``<name>.json``: its scores: Kendall's tau and cycle consistency on held-out
  demonstrations, reward-vs-progress correlation, mean reward curves of held-out
  successes and failures, and the robot check: the reward along scripted-expert
  episodes of the target env (simulator boxes, the robot's own embodiment and look),
  successes and failures, with its Spearman correlation to time; SweepToTop rewards
  also the per-block check (:func:`per_block_rewards`);
- ``<name>_rewards.png``: mean reward curves of those robot episodes.

Demonstration sets missing under ``--data`` are generated first, as ``graphirl-demos all
--failures 30`` would; sets already there are used as they are.
"""

from __future__ import annotations

import argparse
import itertools
import json
import multiprocessing
import os
import shutil
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from graphirl_envs import SWEEP_EMBODIMENTS, SWEEP_ID, SWEEP_IDS, SWEEP_VARIANTS, XARM_TASKS
from graphirl_envs.pretrained import sweep_name
from reward_models.extras import command
from reward_models.shipped import PRETRAINED_DIR, REBUILD_COMMAND

# The MLP ablation is shipped where the SAC comparison (docs/rl-training.md) uses it.
ABLATIONS = (
    *(task.reward for task in XARM_TASKS.values()),
    *(sweep_name(embodiment, "Standard") for embodiment in SWEEP_EMBODIMENTS),
)


@dataclass(frozen=True)
class Recipe:
    name: str
    data: str  # relative to the demonstrations root
    exclude_embodiments: tuple[str, ...]
    model: str
    heldout_failures: str  # relative directory of failed episodes for the evaluation
    env_id: str  # the env the reward is for (robot check)
    node_dropout: float = 0.0  # per-video node dropout (augmentation), see recipes()
    role_swap: tuple[str, ...] = ()  # two nodes for TrainConfig.role_swap, see recipes()
    role_swap_weight: float = 1.0  # TrainConfig.role_swap_weight
    learning_rate: float = 1e-5  # the paper's
    iterations: int = 12000  # the paper's; the command's --iterations overrides it


def recipes() -> list[Recipe]:
    out = []
    for task in XARM_TASKS.values():
        # Push: with the paper's augmentations alone the reward was as high for the
        # gripper parked on the goal (cube untouched) as for the cube pushed half way.
        # Hiding a node for a whole video now and then (p 0.3) makes the embedding
        # track the cube and goal on their own too; it narrows that gap but does not
        # close it (0.5 was worse). The interaction network still barely told the
        # gripper from the cube (the gripper on the goal beside the cube paid more than
        # the task done); the role-swap hinge makes it (docs/experiments.md, Push reward
        # probes). Its weight is 0.3: at 1, on videos that end with the cube on the goal,
        # the embedding grew and, with the cube unmoved, no gripper position paid more
        # than staying put.
        push = task.key == "push"
        out.append(Recipe(task.reward, f"{task.key}/boxes", (), "interaction", f"{task.key}/failures/boxes",
                          task.env_id, node_dropout=0.3 if push else 0.0, role_swap=("gripper", "cube") if push else (),
                          role_swap_weight=0.3))
    for embodiment in SWEEP_EMBODIMENTS:
        for trained_in in SWEEP_VARIANTS:
            rl_variant = next(v for v in SWEEP_VARIANTS if v != trained_in)
            # SweepToTop: at the paper's lr (1e-5, 12,000 iterations) the encoder stayed
            # under-trained: the reward paid little for the last block and stopping
            # after two earned the full expert's return. lr 1e-4 for 4,000 iterations
            # pays every block (docs/experiments.md, SweepToTop: rewards by blocks).
            out.append(Recipe(sweep_name(embodiment, trained_in), f"sweep/{trained_in}", (embodiment.lower(),),
                              "interaction", f"sweep/{trained_in}",
                              SWEEP_ID.format(embodiment=embodiment, variant=rl_variant),
                              learning_rate=1e-4, iterations=4000))
    # The MLP ablations keep the paper's lr and length: they are not yet rebuilt at the
    # SweepToTop graph rewards' settings.
    ablations = [replace(r, name=f"{r.name}_mlp", model="mlp", learning_rate=1e-5, iterations=12000)
                 for r in out if r.name in ABLATIONS]
    return out + ablations


def expert_reward_curves(reward, env_id: str, episodes: int, seed: int) -> dict:
    """The reward along scripted-expert episodes of the target env (each ending 5
    steps after the task is done), clean and heavily perturbed (mostly failing),
    grouped by outcome."""
    import gymnasium as gym

    from graphirl_envs.experts import expert_episode, make_expert, task_done
    from graphirl_envs.sweep.expert import SweepToTopExpert
    from graphirl_envs.sweep.sweep_to_top import SweepToTopEnv

    env = gym.make(env_id, obs_mode="state")
    # SweepToTop: the expert as the shipped rewards were scored.
    make = SweepToTopExpert.as_recorded if isinstance(env.unwrapped, SweepToTopEnv) else make_expert
    curves = {"success": [], "failure": []}
    for episode in range(episodes):
        for noise in (0.0, 2.0):
            expert = make(env, noise_scale=noise, seed=seed + episode)
            infos = expert_episode(env, expert, seed + episode)
            boxes = np.array([i["boxes"] for i in infos])
            visible = np.array([i["boxes_visible"] for i in infos])
            curves["success" if task_done(infos[-1]) else "failure"].append(reward.predict(boxes, visible))
    env.close()
    return summarise_curves(curves)


def summarise_curves(curves: dict[str, list[np.ndarray]]) -> dict:
    """The robot check's scores of reward curves grouped by outcome ("success",
    "failure"): Spearman with time, first and last rewards, the mean resampled curve."""
    from scipy.stats import spearmanr

    from reward_models.evaluate import resample_curve

    summary = {}
    for kind, group in curves.items():
        if not group:
            continue
        rho = [float(spearmanr(np.arange(len(c)), c)[0]) for c in group if np.ptp(c) > 0]
        summary[kind] = {
            "episodes": len(group),
            "spearman_with_time_mean": float(np.mean(rho)) if rho else None,
            "first_reward_mean": float(np.mean([c[0] for c in group])),
            "last_reward_mean": float(np.mean([c[-1] for c in group])),
            "mean_curve": np.mean([resample_curve(c, 26) for c in group], axis=0).round(4).tolist(),
        }
    return summary


PER_BLOCK_NOISE = 0.3  # the noisy expert's action noise: it still delivers blocks, along other paths


def sweep_block_episodes(env_id: str, episodes: int, seed: int, noise_scale: float = PER_BLOCK_NOISE) -> dict:
    """Scripted-expert SweepToTop episodes of ``env_id``, each to the time limit, for
    :func:`per_block_rewards`: ``clean`` and ``noisy`` (noise ``noise_scale``) experts,
    and ``stop_after_1`` / ``stop_after_2``: the clean expert until that many blocks are
    in the band, then standing still (zero action). Every kind holds, per episode,
    its boxes (T+1, N, 4), visibility and blocks in the band per frame."""
    import gymnasium as gym

    from graphirl_envs.experts import make_expert
    from graphirl_envs.sweep.world import BLOCK_COUNT

    env = gym.make(env_id, obs_mode="state")
    kinds = {"clean": (0.0, None), "noisy": (noise_scale, None), "stop_after_1": (0.0, 1), "stop_after_2": (0.0, 2)}
    out = {kind: [] for kind in kinds}
    for kind, (noise, stop) in kinds.items():
        for episode in range(episodes):
            expert = make_expert(env, noise_scale=noise, seed=seed + episode)
            _, info = env.reset(seed=seed + episode)
            expert.reset()
            infos, done = [info], False
            while not done:
                blocks = round(infos[-1]["eval_score"] * BLOCK_COUNT)
                action = expert.act() if stop is None or blocks < stop else np.zeros(env.action_space.shape,
                                                                                         np.float32)
                _, _, terminated, truncated, info = env.step(action)
                infos.append(info)
                done = terminated or truncated
            out[kind].append({"boxes": np.array([i["boxes"] for i in infos]),
                              "visible": np.array([i["boxes_visible"] for i in infos]),
                              "blocks": np.array([round(i["eval_score"] * BLOCK_COUNT) for i in infos])})
    env.close()
    return out


def per_block_rewards(reward, env_id: str, episodes: int = 20, seed: int = 500,
                      recorded: dict | None = None) -> dict:
    """Does a learned SweepToTop reward pay for every block? Over the episodes of
    :func:`sweep_block_episodes` (``recorded``, or rolled out here), the mean reward of
    the frames by blocks in the band (0 to 3; all kinds pooled, one mean per count),
    the smallest step between successive counts, and the learned return (steps after the
    reset) of stopping after two blocks against the full clean expert's, on the seeds
    where the clean expert ended with all three in and the stopping one with two."""
    from graphirl_envs.sweep.world import BLOCK_COUNT

    recorded = recorded if recorded is not None else sweep_block_episodes(env_id, episodes, seed)
    by_blocks: list[list[np.ndarray]] = [[] for _ in range(BLOCK_COUNT + 1)]
    returns = {}
    for kind, group in recorded.items():
        returns[kind] = []
        for episode in group:
            curve = reward.predict(episode["boxes"], episode["visible"])
            for count in range(BLOCK_COUNT + 1):
                by_blocks[count].append(curve[episode["blocks"] == count])
            returns[kind].append((float(curve[1:].sum()), int(episode["blocks"][-1])))
    means = [float(np.concatenate(c).mean()) if sum(map(len, c)) else None for c in by_blocks]
    steps = [b - a for a, b in zip(means, means[1:]) if a is not None and b is not None]
    # A stopped robot coasts on (a LongStick often carries the third block in): only
    # seeds where stopping ended with exactly two in are compared.
    pairs = [(full[0], stop[0]) for full, stop in zip(returns["clean"], returns["stop_after_2"])
             if full[1] == BLOCK_COUNT and stop[1] == 2]
    return {
        "env_id": env_id, "episodes_per_kind": len(recorded["clean"]), "seed": seed,
        "noisy_expert_noise": PER_BLOCK_NOISE,
        "mean_reward_by_blocks": means,
        "frames_by_blocks": [int(sum(map(len, c))) for c in by_blocks],
        "smallest_step": min(steps) if len(steps) == BLOCK_COUNT else None,
        "return_episodes": len(pairs),
        "full_expert_return": float(np.mean([f for f, _ in pairs])) if pairs else None,
        "stop_after_two_return": float(np.mean([s for _, s in pairs])) if pairs else None,
        "stop_after_two_at_least_full": float(np.mean([s >= f for f, s in pairs])) if pairs else None,
    }


def plot_expert_curves(summary: dict, name: str, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.5, 3.0), layout="constrained")
    ax = fig.subplots()
    for kind, colour in (("success", "tab:green"), ("failure", "tab:red")):
        if kind in summary:
            curve = summary[kind]["mean_curve"]
            ax.plot(np.linspace(0, 1, len(curve)), curve, color=colour, label=f"{kind} (n={summary[kind]['episodes']})")
    ax.set_xlabel("normalised time")
    ax.set_ylabel("learned reward")
    ax.set_title(f"{name}: robot expert episodes", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=100)


def build(recipe: Recipe, data_root: Path, out_dir: Path, iterations: int | None, seed: int) -> dict:
    """Train, evaluate and write one shipped reward (on one torch thread; the caller's
    count is restored after); ``iterations`` None: the recipe's."""
    from reward_models.torch_threads import torch_threads

    with torch_threads(1):
        return _build_one(recipe, data_root, out_dir, iterations, seed)


def _build_one(recipe: Recipe, data_root: Path, out_dir: Path, iterations: int | None, seed: int) -> dict:
    from reward_models.augment import AugmentConfig
    from reward_models.data import load_dataset
    from reward_models.evaluate import evaluate, heldout_videos
    from reward_models.reward import LearnedReward
    from reward_models.train import TrainConfig, train

    iterations = recipe.iterations if iterations is None else iterations
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{recipe.name}.safetensors"
        config = TrainConfig(data=str(data_root / recipe.data), output=str(path), model=recipe.model,
                             exclude_embodiments=recipe.exclude_embodiments, iterations=iterations, seed=seed,
                             learning_rate=recipe.learning_rate,
                             augment=AugmentConfig(node_dropout_prob=recipe.node_dropout), role_swap=recipe.role_swap,
                             role_swap_weight=recipe.role_swap_weight,
                             eval_every=0, tensorboard=False, progress=False, log_dir=str(Path(tmp) / "logs"))
        train(config)
        reward = LearnedReward.load(path)
        videos = load_dataset(data_root / recipe.data, node_names=reward.node_names,
                              exclude_embodiments=recipe.exclude_embodiments or None)
        heldout = heldout_videos(reward.metadata, videos, str(path))
        failures = [v for v in load_dataset(data_root / recipe.heldout_failures, node_names=reward.node_names,
                                            exclude_embodiments=recipe.exclude_embodiments or None) if not v.success]
        scores = evaluate(reward, heldout + first_of_each_source(failures, 30), max_pairs=200, seed=seed).to_dict()
        scores.pop("plots", None)
        robot = expert_reward_curves(reward, recipe.env_id, episodes=20, seed=123)
        blocks = per_block_rewards(reward, recipe.env_id) if recipe.env_id in SWEEP_IDS else None
        shutil.copy(path, out_dir / f"{recipe.name}.safetensors")
    record = {"name": recipe.name, "model": recipe.model, "env_id": recipe.env_id, "data": recipe.data,
              "excluded_embodiments": list(recipe.exclude_embodiments), "node_dropout": recipe.node_dropout,
              "role_swap": list(recipe.role_swap), "role_swap_weight": recipe.role_swap_weight,
              "iterations": iterations, "learning_rate": recipe.learning_rate, "seed": seed,
              "heldout_demonstrations": scores, "robot_expert_episodes": robot}
    if blocks is not None:
        record["per_block"] = blocks
    (out_dir / f"{recipe.name}.json").write_text(json.dumps(record, indent=2) + "\n")
    plot_expert_curves(robot, recipe.name, out_dir / f"{recipe.name}_rewards.png")
    return record


def rescore_per_block(recipe: Recipe, out_dir: Path) -> dict:
    """Add (or replace) the per-block check in the JSON of a reward already under
    ``out_dir``, from its checkpoint there; nothing else in the JSON changes."""
    from reward_models.reward import LearnedReward
    from reward_models.torch_threads import torch_threads

    path = out_dir / f"{recipe.name}.json"
    if not path.is_file():
        raise SystemExit(f"{path} does not exist: build {recipe.name} first")
    record = json.loads(path.read_text())
    with torch_threads(1):
        record["per_block"] = per_block_rewards(LearnedReward.load(out_dir / f"{recipe.name}.safetensors"),
                                                recipe.env_id)
    path.write_text(json.dumps(record, indent=2) + "\n")
    return record["per_block"]


def _build_job(job) -> dict:
    return build(*job)


def first_of_each_source(videos: list, count: int) -> list:
    """Up to ``count`` videos taken in turn from each embodiment (a sweep failure set
    holds three, sorted by path: its first 30 were all one embodiment's)."""
    groups: dict[str, list] = {}
    for video in videos:
        groups.setdefault(video.source.embodiment, []).append(video)
    interleaved = [v for round_ in itertools.zip_longest(*groups.values()) for v in round_ if v is not None]
    return interleaved[:count]


def generate_missing_sets(tasks: set[str], data: Path, workers: int) -> None:
    """Generate, as ``graphirl-demos all --failures 30`` would, the sets of ``tasks``
    (``reach``, ``push``, ``peg_in_box``, ``sweep``) that are not under ``data``; sets
    already there, the user's own included, are left alone."""
    from graphirl_envs import SWEEP_EMBODIMENTS, SWEEP_VARIANTS
    from graphirl_envs.demos.generate import main as generate

    common = ["--out", str(data), "--failures", "30", "--no-progress"]
    workers = max(1, min(workers, os.cpu_count() or 1))  # the range graphirl-demos takes; the sets do not depend on it
    for task in sorted(tasks - {"sweep"}):
        if not (data / task).is_dir():
            generate(["hand", "--task", task, "--workers", str(workers), *common])
    if "sweep" in tasks:
        for variant in SWEEP_VARIANTS:
            for embodiment in SWEEP_EMBODIMENTS:
                if not (data / "sweep" / variant / embodiment).is_dir():
                    generate(["sweep", "--embodiment", embodiment, "--variant", variant, *common])


@command(REBUILD_COMMAND)
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog=REBUILD_COMMAND, description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=Path("data/demos"), help="demonstrations root")
    parser.add_argument("--out", type=Path, default=PRETRAINED_DIR)
    parser.add_argument("--only", nargs="+", default=None, help="rebuild only these rewards")
    parser.add_argument("--iterations", type=int, default=None, help="default: each recipe's (12,000, the paper's; "
                        "SweepToTop graph rewards 4,000 at lr 1e-4)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rescore-per-block", action="store_true",
                        help="no training: add the per-block check to the SweepToTop rewards' JSON under --out")
    args = parser.parse_args(argv)
    chosen = [r for r in recipes() if args.only is None or r.name in args.only]
    unknown = set(args.only or ()) - {r.name for r in chosen}
    if unknown:
        raise SystemExit(f"unknown reward names {sorted(unknown)}; known: {[r.name for r in recipes()]}")
    if args.rescore_per_block:
        for recipe in chosen:
            if recipe.env_id in SWEEP_IDS:
                blocks = rescore_per_block(recipe, args.out)
                print(f"{recipe.name}: mean reward by blocks in the band {np.round(blocks['mean_reward_by_blocks'], 2)}",
                      flush=True)
        return
    generate_missing_sets({r.data.split("/")[0] for r in chosen}, args.data, args.workers)
    # Checked before any training: the evaluation reads failed episodes, which a data
    # set generated with --failures 0 lacks.
    missing = sorted({str(args.data / d) for r in chosen for d in (r.data, r.heldout_failures)
                      if not (args.data / d).is_dir()})
    if missing:
        raise SystemExit(f"missing demonstration folders {missing}: generate them, failed episodes included, "
                         f"with `graphirl-demos all --out {args.data} --failures 30` (or one set with "
                         f"`graphirl-demos hand --task TASK --failures 30`)")
    jobs = [(r, args.data, args.out, args.iterations, args.seed) for r in chosen]
    with multiprocessing.get_context("forkserver").Pool(max(1, args.workers)) as pool:
        for record in pool.imap_unordered(_build_job, jobs):
            held = record["heldout_demonstrations"]
            robot = record["robot_expert_episodes"].get("success", {})
            print(f"{record['name']}: held-out tau {held['kendall_tau']:.3f}, robot expert spearman "
                  f"{robot.get('spearman_with_time_mean')}", flush=True)


if __name__ == "__main__":
    main()
