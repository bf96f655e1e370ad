"""Does a learned SweepToTop reward pay for every block put in the band?

    python bench/probe_sweep_blocks.py [--embodiments Gripper LongStick] [--trained-in Standard]
        [--checkpoints NAME_OR_PATH ... | --folder DIR] [--episodes 20]

For each embodiment, rolls out the scripted expert in the reward's RL env (the other
variant) to the time limit: clean, noisy (noise 0.3) and stopping after one or two
blocks (standing still after), and prints, per reward, the mean learned reward of the
frames by blocks in the band (0/1/2/3), the smallest step between successive counts,
and the learned return of stopping after two blocks against the full expert's, on
the seeds where stopping ended with two blocks in and finishing with three
(``graphirl_envs.rebuild_rewards.per_block_rewards``, the check in each shipped
reward's JSON), for the shipped graph reward and its MLP ablation where one is
shipped. A reward that pays every block steps up by a clear margin at each count,
and stopping after two earns clearly less than finishing. Not a speed benchmark; it
prints a markdown table.

With ``--checkpoints``, every checkpoint is scored on the first embodiment's env;
with ``--folder``, the rewards of the shipped names found there (an earlier build).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from graphirl_envs import SWEEP_EMBODIMENTS, SWEEP_ID, SWEEP_VARIANTS
from graphirl_envs import pretrained
from graphirl_envs.pretrained import sweep_name
from graphirl_envs.rebuild_rewards import per_block_rewards, sweep_block_episodes
from reward_models.reward import LearnedReward


def row(name: str, scores: dict) -> str:
    means = " / ".join(f"{m:.2f}" if m is not None else "–" for m in scores["mean_reward_by_blocks"])
    step = scores["smallest_step"]
    returns = (f"{scores['stop_after_two_return']:.1f} / {scores['full_expert_return']:.1f} | "
               f"{scores['stop_after_two_at_least_full']:.2f}" if scores["return_episodes"] else "– | –")
    return (f"| {name} | {means} | {step:.2f} | {returns} | {scores['return_episodes']} |" if step is not None
            else f"| {name} | {means} | – | {returns} | {scores['return_episodes']} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--embodiments", nargs="+", default=list(SWEEP_EMBODIMENTS), choices=SWEEP_EMBODIMENTS)
    parser.add_argument("--trained-in", nargs="+", default=["Standard"], choices=SWEEP_VARIANTS,
                        help="the shipped rewards' training variant(s); the RL env is the other")
    parser.add_argument("--checkpoints", nargs="+", default=None, help="score these instead of the shipped rewards")
    parser.add_argument("--folder", type=Path, default=None, help="score <folder>/<name>.safetensors instead")
    parser.add_argument("--episodes", type=int, default=20, help="episodes of each kind")
    parser.add_argument("--seed", type=int, default=500)
    args = parser.parse_args()
    print(f"{args.episodes} episodes of each kind (clean, noisy, stopping after 1 and 2 blocks), seeds from "
          f"{args.seed}\n")
    print("| reward | mean reward by blocks in the band 0 / 1 / 2 / 3 | smallest step | learned return, "
          "stop after two / full expert | share of those seeds where stopping pays >= finishing | seeds "
          "compared (stopping ended with two in, the full expert with three) |")
    print("|---|---|---:|---:|---:|---:|")
    for trained_in in args.trained_in:
        rl_variant = next(v for v in SWEEP_VARIANTS if v != trained_in)
        embodiments = args.embodiments[:1] if args.checkpoints else args.embodiments
        for embodiment in embodiments:
            env_id = SWEEP_ID.format(embodiment=embodiment, variant=rl_variant)
            recorded = sweep_block_episodes(env_id, args.episodes, args.seed)
            name = sweep_name(embodiment, trained_in)
            shipped = [name] + [f"{name}_mlp"] * (f"{name}_mlp" in pretrained.available())
            if args.folder:
                shipped = [str(args.folder / f"{n}.safetensors") for n in shipped
                           if (args.folder / f"{n}.safetensors").is_file()]
            for checkpoint in args.checkpoints or shipped:
                reward = LearnedReward.load(pretrained.resolve(checkpoint))
                print(row(f"`{Path(checkpoint).stem}` on {env_id}", per_block_rewards(reward, env_id, seed=args.seed,
                                                                           recorded=recorded)), flush=True)


if __name__ == "__main__":
    main()
