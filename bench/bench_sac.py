"""SAC with the env reward, the GraphIRL reward and the MLP-ablation reward.

    python bench/bench_sac.py --run                  # every task x reward (long: hours on 2 cores)
    python bench/bench_sac.py --run --tasks reach --seeds 0 1
    python bench/bench_sac.py --table                # the README table and curves.png from the saved results

Identical SAC settings for every reward (:class:`graphirl_envs.train_sac.SACArgs`
defaults, state policy); success is evaluated every ``eval_every`` steps over 50
episodes. Each run's learning curve is saved to ``bench/results/sac/<task>__<reward>
__seed<k>.json`` (the table is built from those files).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import tempfile
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "sac"
TASKS = {
    "reach": ("GraphIRL/XArmReach-v0", 50_000, 5_000),
    "push": ("GraphIRL/XArmPush-v0", 300_000, 25_000),
    "peg_in_box": ("GraphIRL/XArmPegInBox-v0", 200_000, 20_000),
    "sweep_longstick": ("GraphIRL/SweepToTop-LongStick-Diverse-v0", 200_000, 20_000),
}
REWARDS = {
    "env": {"reward": "env"},
    "graphirl": {"reward": "learned"},
    "mlp": {"reward": "learned", "checkpoint_suffix": "_mlp"},
}
LABELS = {"env": "env reward", "graphirl": "GraphIRL", "mlp": "MLP ablation"}


def run_one(job) -> Path:
    from graphirl_envs import pretrained
    from graphirl_envs.train_sac import SACArgs, train

    task, reward, seed = job
    env_id, steps, every = TASKS[task]
    options = dict(REWARDS[reward])
    checkpoint = None
    if "checkpoint_suffix" in options:
        import gymnasium as gym

        import graphirl_envs  # noqa: F401

        checkpoint = pretrained.default_name(gym.make(env_id).unwrapped) + options.pop("checkpoint_suffix")
    with tempfile.TemporaryDirectory() as tmp:
        result = train(SACArgs(env_id=env_id, reward=options["reward"], checkpoint=checkpoint, total_steps=steps,
                               eval_every=every, seed=seed, video_episodes=0, progress=False, out=Path(tmp)))
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{task}__{reward}__seed{seed}.json"
    result["config"]["out"] = None
    path.write_text(json.dumps({"task": task, "reward": reward, "seed": seed, "checkpoint": checkpoint,
                                **result}, indent=2) + "\n")
    return path


def load_results() -> dict[tuple[str, str], list[dict]]:
    rows: dict[tuple[str, str], list[dict]] = {}
    for path in sorted(RESULTS.glob("*.json")):
        record = json.loads(path.read_text())
        rows.setdefault((record["task"], record["reward"]), []).append(record)
    return rows


def first_reaching(evaluations: list[dict], level: float) -> int | None:
    return next((e["steps"] for e in evaluations if e["success_rate"] >= level), None)


def table() -> str:
    """Final success rate per task and reward (mean over seeds), the best evaluation,
    and the first evaluation at which any seed reached 0.8."""
    rows = load_results()
    lines = ["| task (env steps) | env reward | GraphIRL | MLP ablation |", "|---|---:|---:|---:|"]
    for task, (env_id, steps, _) in TASKS.items():
        cells = []
        for reward in REWARDS:
            runs = rows.get((task, reward), [])
            if not runs:
                cells.append("not run")
                continue
            finals = [r["evaluations"][-1]["success_rate"] for r in runs]
            best = max(e["success_rate"] for r in runs for e in r["evaluations"])
            reached = [s for s in (first_reaching(r["evaluations"], 0.8) for r in runs) if s is not None]
            seeds = f"{len(runs)} seed{'s' if len(runs) > 1 else ''}"
            at = f", >= 0.8 at {min(reached) // 1000}k" if reached else ""
            cells.append(f"{sum(finals) / len(finals):.2f} (best {best:.2f}{at}; {seeds})")
        lines.append(f"| {env_id.split('/')[1]} ({steps // 1000}k) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(path: Path) -> None:
    """Success rate against env steps, one panel per task, one line per reward and seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = load_results()
    fig, axes = plt.subplots(1, len(TASKS), figsize=(4 * len(TASKS), 3.2), sharey=True)
    for ax, (task, (env_id, steps, _)) in zip(axes, TASKS.items()):
        for reward, colour in zip(REWARDS, ("tab:grey", "tab:blue", "tab:orange")):
            for k, run in enumerate(rows.get((task, reward), [])):
                ev = run["evaluations"]
                ax.plot([e["steps"] / 1000 for e in ev], [e["success_rate"] for e in ev], color=colour,
                        marker=".", label=LABELS[reward] if k == 0 else None)
        ax.set_title(env_id.split("/")[1], fontsize=9)
        ax.set_xlim(0, steps / 1000)
        ax.set_xlabel("env steps (k)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate (50 episodes)")
    axes[0].set_ylim(-0.02, 1.02)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", action="store_true")
    parser.add_argument("--table", action="store_true")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--rewards", nargs="+", default=list(REWARDS), choices=list(REWARDS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    if args.run:
        jobs = [(t, r, s) for t in args.tasks for r in args.rewards for s in args.seeds]
        if args.workers <= 1:
            for job in jobs:
                print(f"wrote {run_one(job)}", flush=True)
        else:
            with multiprocessing.get_context("forkserver").Pool(args.workers) as pool:
                for path in pool.imap_unordered(run_one, jobs):
                    print(f"wrote {path}", flush=True)
    if args.table or not args.run:
        print(table())
        plot(RESULTS / "curves.png")
        print(f"wrote {RESULTS / 'curves.png'}")


if __name__ == "__main__":
    main()
