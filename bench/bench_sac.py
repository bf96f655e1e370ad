"""SAC with the env reward, the GraphIRL reward and the MLP-ablation reward.

    python bench/bench_sac.py --run                  # every task x reward (long: hours on 2 cores)
    python bench/bench_sac.py --run --tasks reach --seeds 0 1
    python bench/bench_sac.py --table                # the SAC table and curves.png from the saved results
    python bench/bench_sac.py --run --tasks push --rewards graphirl --variant utd05 --set gradient_steps=2
                                                     # other SAC settings: saved to sac_variants/, not the table

Identical SAC settings for every reward (:class:`graphirl_envs.train_sac.SACArgs`
defaults, state policy, and the per-task changes in ``TASK_SAC_SETTINGS``); success is
evaluated every ``eval_every`` steps over 50 episodes. Each run's learning curve is
saved to ``bench/results/sac/<task>__<reward>__seed<k>.json`` (the table is built from
those files).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import multiprocessing
import re
import tempfile
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "sac"
VARIANT_RESULTS = RESULTS.parent / "sac_variants"  # runs with other SAC settings than the table's
TASKS = {
    "reach": ("GraphIRL/XArmReach-v0", 50_000, 5_000),
    "push": ("GraphIRL/XArmPush-v0", 300_000, 25_000),
    "peg_in_box": ("GraphIRL/XArmPegInBox-v0", 200_000, 20_000),
    "sweep_longstick": ("GraphIRL/SweepToTop-LongStick-Diverse-v0", 200_000, 20_000),
    "sweep_shortstick": ("GraphIRL/SweepToTop-ShortStick-Diverse-v0", 200_000, 20_000),
    "sweep_mediumstick": ("GraphIRL/SweepToTop-MediumStick-Diverse-v0", 200_000, 20_000),
    "sweep_gripper": ("GraphIRL/SweepToTop-Gripper-Diverse-v0", 200_000, 20_000),
}
# Settings that differ from the SACArgs defaults for one task, the same for every reward
# (the runs that chose them: docs/experiments.md, bench/results/sac_variants/).
# Push: 3-step returns, as the cube moves only after the fingers reach it and one-step
# targets pass the push's payoff back one step per update; and a standardised state
# (--normalize-obs), as the entries that matter (cube - TCP, goal - cube) move by
# centimetres against positions near 1.3 m.
# SweepToTop: gamma 0.99 (XIRL's for this benchmark) and 3-step returns; the other
# embodiments get the LongStick's settings unchanged.
SWEEP_SAC_SETTINGS = {"gamma": 0.99, "n_steps": 3}
TASK_SAC_SETTINGS = {"push": {"n_steps": 3, "normalize_obs": True},
                     **{task: SWEEP_SAC_SETTINGS for task in TASKS if task.startswith("sweep_")}}
REWARDS = {
    "env": {"reward": "env"},
    "graphirl": {"reward": "learned"},
    "mlp": {"reward": "learned", "checkpoint_suffix": "_mlp"},
}
LABELS = {"env": "env reward", "graphirl": "GraphIRL", "mlp": "MLP ablation"}


@functools.cache
def default_checkpoint(task: str) -> str:
    """The name of the package's reward for a task."""
    import gymnasium as gym

    import graphirl_envs  # noqa: F401
    from graphirl_envs import pretrained

    env = gym.make(TASKS[task][0])
    try:
        return pretrained.default_name(env.unwrapped)
    finally:
        env.close()


def checkpoint_name(task: str, reward: str) -> str | None:
    """The shipped checkpoint a (task, reward) cell trains with; None: the package's
    default for the task (and for the env reward, which has none)."""
    suffix = REWARDS[reward].get("checkpoint_suffix")
    return None if suffix is None else default_checkpoint(task) + suffix


def checkpoint_checksum(task: str, reward: str) -> str | None:
    """The checksum of the weights a cell's reward has now (None for the env reward)."""
    if REWARDS[reward]["reward"] != "learned":
        return None
    return weights_checksum(task, checkpoint_name(task, reward))


def weights_checksum(task: str, checkpoint: str | None) -> str:
    """The checksum of a learned reward's weights: a shipped name, a path, or None (the
    task's default)."""
    from graphirl_envs.pretrained import PRETRAINED_DIR, is_shipped_name
    from reward_models.checkpoint import read_metadata

    checkpoint = checkpoint or default_checkpoint(task)
    path = PRETRAINED_DIR / f"{checkpoint}.safetensors" if is_shipped_name(checkpoint) else Path(checkpoint)
    return read_metadata(path)["tensor_sha256"]


def run_one(job) -> Path:
    """One (task, reward, seed) run; a variant (name, SACArgs overrides) goes to
    ``sac_variants/`` instead of the table's results."""
    from graphirl_envs.train_sac import SACArgs, train

    task, reward, seed, variant, keep = job
    env_id, steps, every = TASKS[task]
    settings = TASK_SAC_SETTINGS.get(task, {})
    if variant is not None:
        settings = {**settings, **variant[1]}
    checkpoint, checksum = checkpoint_name(task, reward), checkpoint_checksum(task, reward)
    name = f"{task}{'' if variant is None else '_' + variant[0]}__{reward}__seed{seed}"
    base = {"env_id": env_id, "reward": REWARDS[reward]["reward"], "checkpoint": checkpoint, "total_steps": steps,
            "eval_every": every, "seed": seed, "video_episodes": 0, "progress": False}
    effective = {**base, **settings}
    if variant is not None and ("checkpoint" in variant[1] or "reward" in variant[1]):
        # The record names the reward the run trained with, not the cell's.
        checkpoint = effective["checkpoint"]
        checksum = weights_checksum(task, checkpoint) if effective["reward"] == "learned" else None
    with contextlib.nullcontext(Path(keep) / name) if keep else tempfile.TemporaryDirectory() as out:
        result = train(SACArgs(**{**effective, "out": Path(out)}))
    result["config"]["out"] = None
    record = {"task": task, "reward": reward, "seed": seed, "checkpoint": checkpoint, "checkpoint_sha256": checksum}
    if variant is None:
        path = RESULTS / f"{name}.json"
    else:
        record["variant"] = variant[0]
        path = VARIANT_RESULTS / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({**record, **result}, indent=2) + "\n")
    return path


def parse_variant(name: str | None, overrides: list[str]) -> tuple[str, dict] | None:
    """``--variant NAME --set gradient_steps=4 net_arch=128,128`` -> (NAME, SACArgs overrides)."""
    import dataclasses

    from graphirl_envs.train_sac import SACArgs

    if name is None:
        if overrides:
            raise SystemExit("--set needs --variant NAME (variant runs are saved apart from the table's)")
        return None
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name) or ".." in name:
        # It names files in sac_variants/: a "/" or ".." would put them elsewhere (the table's folder, say).
        raise SystemExit(f"--variant {name!r}: use letters, digits, '_', '-' and '.' only")
    fields = {f.name: f for f in dataclasses.fields(SACArgs)}
    values: dict = {}
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or key not in fields:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE with KEY one of {sorted(fields)}")
        default = getattr(SACArgs(), key)
        if isinstance(default, tuple):
            values[key] = tuple(int(v) for v in text.split(","))
        elif isinstance(default, bool):
            values[key] = text.lower() in ("1", "true", "yes")
        elif default is None:  # buffer_size is a number, checkpoint and distance names
            values[key] = int(text) if key == "buffer_size" else text
        else:
            values[key] = type(default)(text)
    return name, values


SAC_SETTING_KEYS = ("policy", "n_envs", "learning_starts", "batch_size", "buffer_size", "learning_rate", "gamma",
                    "tau", "n_steps", "her", "gradient_steps", "net_arch", "normalize_obs")


def settings_differing(task: str, config: dict) -> dict:
    """The SAC settings in which a saved run differs from what the table's runs use now
    (a setting missing from an older run's config had its default then, as now)."""
    import dataclasses

    from graphirl_envs.train_sac import SACArgs, replay_buffer_size

    expected = {**dataclasses.asdict(SACArgs()), **TASK_SAC_SETTINGS.get(task, {})}
    differing = {}
    for key in SAC_SETTING_KEYS:
        want, got = expected[key], config.get(key, getattr(SACArgs(), key))
        if key == "buffer_size":
            want = replay_buffer_size(want, expected["policy"])
            got = replay_buffer_size(got, config.get("policy", "state"))
        if (list(want) if isinstance(want, tuple) else want) != (list(got) if isinstance(got, tuple) else got):
            differing[key] = got
    return differing


def run_differences(record: dict) -> dict:
    """What in a saved run is not the table's: env, reward, steps, evaluation schedule
    and episodes, and an evaluation at the last step."""
    env_id, steps, every = TASKS[record["task"]]
    config, wanted = record["config"], REWARDS[record["reward"]]["reward"]
    expected = {"env_id": env_id, "reward": wanted, "total_steps": steps, "eval_every": every, "eval_episodes": 50}
    wrong = {key: config.get(key) for key, value in expected.items() if config.get(key) != value}
    if record["evaluations"][-1]["steps"] != steps:
        wrong["last_evaluation"] = record["evaluations"][-1]["steps"]
    return wrong


def load_results() -> dict[tuple[str, str], list[dict]]:
    """The table's runs; one trained with other SAC settings than the table's is an error
    (it belongs in sac_variants/)."""
    rows: dict[tuple[str, str], list[dict]] = {}
    for path in sorted(RESULTS.glob("*.json")):
        record = json.loads(path.read_text())
        differing = settings_differing(record["task"], record["config"])
        if differing:
            raise SystemExit(f"{path}: trained with other SAC settings than the table's: {differing}")
        wrong = run_differences(record)
        if wrong:
            raise SystemExit(f"{path}: not a run of the table's length and evaluation: {wrong}")
        rows.setdefault((record["task"], record["reward"]), []).append(record)
    return rows


def first_reaching(evaluations: list[dict], level: float) -> int | None:
    return next((e["steps"] for e in evaluations if e["success_rate"] >= level), None)


def table() -> str:
    """Final success rate per task and reward (mean over seeds), the best evaluation,
    and the first evaluation at which any seed reached 0.8. Runs that trained with
    other weights than the reward shipped now count only where no run used the current
    weights, and the cell is marked."""
    rows = load_results()
    lines = ["| task (env steps) | env reward | GraphIRL | MLP ablation |", "|---|---:|---:|---:|"]
    earlier = False
    for task, (env_id, steps, _) in TASKS.items():
        cells = []
        for reward in REWARDS:
            runs = rows.get((task, reward), [])
            if not runs:
                cells.append("not run")
                continue
            # Runs on the reward shipped now make the cell; runs on an earlier one only
            # when there are none yet (marked either way).
            current = checkpoint_checksum(task, reward)
            on_current = [r for r in runs if r.get("checkpoint_sha256") == current]
            old = len(runs) - len(on_current)
            if on_current:
                runs = on_current
            finals = [r["evaluations"][-1]["success_rate"] for r in runs]
            best = max(e["success_rate"] for r in runs for e in r["evaluations"])
            reached = [s for s in (first_reaching(r["evaluations"], 0.8) for r in runs) if s is not None]
            seeds = f"{len(runs)} seed{'s' if len(runs) > 1 else ''}"
            at = f", >= 0.8 at {min(reached) // 1000}k" if reached else ""
            if not old:
                mark = ""
            elif on_current:
                mark = f"; {old} more with an earlier reward not counted*"
            else:
                mark = f"; {old} with an earlier reward*"
            earlier |= bool(old)
            cells.append(f"{sum(finals) / len(finals):.2f} (best {best:.2f}{at}; {seeds}{mark})")
        lines.append(f"| {env_id.split('/')[1]} ({steps // 1000}k) | " + " | ".join(cells) + " |")
    if earlier:
        lines.append("\n\\* trained with an earlier version of the shipped reward (other weights than "
                     "`reward_models/pretrained/` holds now)")
    return "\n".join(lines)


def plot(path: Path) -> None:
    """Success rate against env steps, one panel per task, one line per reward and seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = load_results()
    columns = 4
    grid_rows = -(-len(TASKS) // columns)
    fig, axes = plt.subplots(grid_rows, columns, figsize=(4 * columns, 3.2 * grid_rows), sharey=True, squeeze=False)
    for ax in axes.flat[len(TASKS):]:
        ax.set_visible(False)
    for ax, (task, (env_id, steps, _)) in zip(axes.flat, TASKS.items()):
        for reward, colour in zip(REWARDS, ("tab:grey", "tab:blue", "tab:orange")):
            for k, run in enumerate(rows.get((task, reward), [])):
                ev = run["evaluations"]
                ax.plot([e["steps"] / 1000 for e in ev], [e["success_rate"] for e in ev], color=colour,
                        marker=".", label=LABELS[reward] if k == 0 else None)
        ax.set_title(env_id.split("/")[1], fontsize=9)
        ax.set_xlim(0, steps / 1000)
        ax.set_xlabel("env steps (k)")
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("success rate (50 episodes)")
    axes[0, 0].set_ylim(-0.02, 1.02)
    axes[0, 0].legend(fontsize=8)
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
    parser.add_argument("--variant", help="save the runs as this named variant, in sac_variants/")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                        help="SACArgs overrides for a --variant, e.g. gradient_steps=4 net_arch=128,128")
    parser.add_argument("--keep", metavar="DIR", help="keep each run's train_sac output (the policy) in DIR/<run>")
    args = parser.parse_args()
    variant = parse_variant(args.variant, args.set)
    if args.run:
        jobs = [(t, r, s, variant, args.keep) for t in args.tasks for r in args.rewards for s in args.seeds]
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
