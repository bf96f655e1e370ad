"""The SAC results table: its tasks, rewards and settings, and the table and curves
built from saved runs (``bench/bench_sac.py --table`` and ``graphirl grid``).

A run's record is one JSON file: ``task``, ``reward`` (a column: ``env``, ``graphirl``,
``mlp`` or a grid's own reward label), ``seed``, ``checkpoint``, ``checkpoint_sha256``
and :func:`graphirl_envs.rl.train`'s ``config``, ``evaluations`` and
``steps_per_second``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

import gymnasium as gym

from graphirl_envs import pretrained
from graphirl_envs.pretrained import PRETRAINED_DIR, is_shipped_name
from graphirl_envs.rl.options import SACArgs, replay_buffer_size
from reward_models.checkpoint import read_metadata

TASKS = {
    "reach": ("GraphIRL/XArmReach-v0", 50_000, 5_000),
    "push": ("GraphIRL/XArmPush-v0", 300_000, 25_000),
    "peg_in_box": ("GraphIRL/XArmPegInBox-v0", 200_000, 20_000),
    "sweep_longstick": ("GraphIRL/SweepToTop-LongStick-Diverse-v0", 200_000, 20_000),
    "sweep_shortstick": ("GraphIRL/SweepToTop-ShortStick-Diverse-v0", 200_000, 20_000),
    "sweep_mediumstick": ("GraphIRL/SweepToTop-MediumStick-Diverse-v0", 200_000, 20_000),
    "sweep_gripper": ("GraphIRL/SweepToTop-Gripper-Diverse-v0", 200_000, 20_000),
}
# Settings that differ from the SACArgs defaults for one task, the same for every reward.
# Push: 3-step returns. The cube moves only after the fingers reach it, so one-step
# targets pass the push's payoff back one step per update; with the env reward the two
# seeds ended at 0.56 and 0.44 success at 300k steps, against 0.00 and 0.32.
# Hindsight experience replay (--her, one-step targets only) did worse: 0.12 with the GraphIRL
# reward from before the role-swap hinge and 0.10 with the env reward at 300k, one seed each
# (bench/results/sac_variants/).
# Push also standardises the state (--normalize-obs): the cube-to-TCP and cube-to-goal
# entries that matter move by centimetres against positions near 1.3 m. Mean final
# success over three seeds at 300k went from 0.43 to 0.71 (env), 0.26 to 0.40 (GraphIRL)
# and 0.08 to 0.59 (MLP), on the Push rewards of before (demonstrations that ended at the
# 10 cm success radius: sac_variants/push_10cm_demos__*); the runs without it are
# sac_variants/push_no_obsnorm__*.
# SweepToTop: gamma 0.99 (XIRL's for this benchmark) and 3-step returns. With gamma 0.95
# and one-step targets, three seeds each ended at 0.98 (env), 0.57 (GraphIRL) and 0.68
# (MLP) at 200k (sac_variants/sweep_longstick_gamma095__*); gamma 0.99 alone left
# GraphIRL at 0.47 (seed 0, sac_variants/sweep_longstick_g99__*).
# The other embodiments get the LongStick's settings unchanged.
SWEEP_SAC_SETTINGS = {"gamma": 0.99, "n_steps": 3}
TASK_SAC_SETTINGS = {"push": {"n_steps": 3, "normalize_obs": True},
                     **{task: SWEEP_SAC_SETTINGS for task in TASKS if task.startswith("sweep_")}}
REWARDS = {
    "env": {"reward": "env"},
    "graphirl": {"reward": "learned"},
    "mlp": {"reward": "learned", "checkpoint_suffix": "_mlp"},
}
LABELS = {"env": "env reward", "graphirl": "GraphIRL", "mlp": "MLP ablation"}
SAC_SETTING_KEYS = ("policy", "n_envs", "learning_starts", "batch_size", "buffer_size", "learning_rate", "gamma",
                    "tau", "n_steps", "her", "gradient_steps", "net_arch", "normalize_obs")


@functools.cache
def default_checkpoint(task: str) -> str:
    """The name of the package's reward for a task."""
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
    task's default). A missing or unreadable file raises OSError or ValueError."""
    checkpoint = checkpoint or default_checkpoint(task)
    path = PRETRAINED_DIR / f"{checkpoint}.safetensors" if is_shipped_name(checkpoint) else Path(checkpoint)
    return read_metadata(path)["tensor_sha256"]


def settings_differing(task: str, config: dict) -> dict:
    """The SAC settings in which a saved run differs from what the table's runs use now
    (a setting missing from an older run's config had its default then, as now)."""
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
    config = record["config"]
    wanted = REWARDS[record["reward"]]["reward"] if record["reward"] in REWARDS else "learned"
    expected = {"env_id": env_id, "reward": wanted, "total_steps": steps, "eval_every": every, "eval_episodes": 50}
    wrong = {key: config.get(key) for key, value in expected.items() if config.get(key) != value}
    if record["evaluations"][-1]["steps"] != steps:
        wrong["last_evaluation"] = record["evaluations"][-1]["steps"]
    return wrong


Rows = dict[tuple[str, str], list[dict]]


def group(records: list[dict]) -> Rows:
    """Records by (task, reward) cell."""
    rows: Rows = {}
    for record in records:
        rows.setdefault((record["task"], record["reward"]), []).append(record)
    return rows


def load_results(folder: Path) -> Rows:
    """The table's runs saved in ``folder``; one trained with other SAC settings or
    another length than the table's is an error (it belongs in sac_variants/)."""
    records = []
    for path in sorted(Path(folder).glob("*.json")):
        record = json.loads(path.read_text())
        differing = settings_differing(record["task"], record["config"])
        if differing:
            raise SystemExit(f"{path}: trained with other SAC settings than the table's: {differing}")
        wrong = run_differences(record)
        if wrong:
            raise SystemExit(f"{path}: not a run of the table's length and evaluation: {wrong}")
        records.append(record)
    return group(records)


def first_reaching(evaluations: list[dict], level: float) -> int | None:
    return next((e["steps"] for e in evaluations if e["success_rate"] >= level), None)


def current_checksum(task: str, reward: str, runs: list[dict]) -> str | None:
    """The checksum of the weights a cell's reward has now: a shipped reward's, or for a
    grid's own reward, that of the file its runs name (None if it is gone)."""
    if reward in REWARDS:
        return checkpoint_checksum(task, reward)
    if runs[0]["checkpoint_sha256"] is None:  # the env reward under another label
        return None
    try:
        return weights_checksum(task, runs[0]["config"].get("checkpoint") or runs[0]["checkpoint"])
    except (OSError, ValueError, KeyError):
        return None


def _steps_label(task: str, runs_of_task: list[dict]) -> int:
    lengths = {r["config"]["total_steps"] for r in runs_of_task}
    return lengths.pop() if len(lengths) == 1 else TASKS[task][1]


def table(rows: Rows, tasks: list[str] | None = None, rewards: list[str] | None = None) -> str:
    """Final success rate per task and reward (mean over seeds), the best evaluation,
    and the first evaluation at which any seed reached 0.8. Runs that trained with
    other weights than the reward has now count only where no run used the current
    weights, and the cell is marked. Columns: ``rewards`` (default the table's three)."""
    tasks = list(TASKS) if tasks is None else tasks
    rewards = list(REWARDS) if rewards is None else rewards
    lines = ["| task (env steps) | " + " | ".join(LABELS.get(r, r) for r in rewards) + " |",
             "|---|" + "---:|" * len(rewards)]
    earlier = False
    for task in tasks:
        cells = []
        for reward in rewards:
            runs = rows.get((task, reward), [])
            if not runs:
                cells.append("not run")
                continue
            # Runs on the reward's current weights make the cell; runs on earlier ones
            # only when there are none yet (marked either way).
            current = current_checksum(task, reward, runs)
            on_current = [r for r in runs if r.get("checkpoint_sha256") == current]
            old = len(runs) - len(on_current)
            if on_current:
                runs = on_current
            finals = [r["evaluations"][-1]["success_rate"] for r in runs]
            best = max(e["success_rate"] for r in runs for e in r["evaluations"])
            reached = [s for s in (first_reaching(r["evaluations"], 0.8) for r in runs) if s is not None]
            seeds = f"{len(runs)} seed{'s' if len(runs) > 1 else ''}"
            at = f", >= 0.8 at {_thousands(min(reached))}" if reached else ""
            if not old:
                mark = ""
            elif on_current:
                mark = f"; {old} more with an earlier reward not counted*"
            else:
                mark = f"; {old} with an earlier reward*"
            earlier |= bool(old)
            cells.append(f"{sum(finals) / len(finals):.2f} (best {best:.2f}{at}; {seeds}{mark})")
        task_runs = [r for reward in rewards for r in rows.get((task, reward), [])]
        steps = _steps_label(task, task_runs) if task_runs else TASKS[task][1]
        lines.append(f"| {TASKS[task][0].split('/')[1]} ({_thousands(steps)}) | " + " | ".join(cells) + " |")
    if earlier:
        lines.append("\n\\* trained with an earlier version of the reward (other weights than "
                     "its checkpoint holds now)")
    return "\n".join(lines)


def _thousands(steps: int) -> str:
    """50000 -> '50k'; a length that is no whole thousand as it is (short grid runs)."""
    return f"{steps // 1000}k" if steps % 1000 == 0 else str(steps)


def plot(rows: Rows, path: Path, tasks: list[str] | None = None, rewards: list[str] | None = None) -> None:
    """Success rate against env steps, one panel per task, one line per reward and seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(TASKS) if tasks is None else tasks
    rewards = list(REWARDS) if rewards is None else rewards
    columns = min(4, len(tasks))
    grid_rows = -(-len(tasks) // columns)
    fig, axes = plt.subplots(grid_rows, columns, figsize=(4 * columns, 3.2 * grid_rows), sharey=True, squeeze=False)
    for ax in axes.flat[len(tasks):]:
        ax.set_visible(False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fixed = {"env": "tab:grey", "graphirl": "tab:blue", "mlp": "tab:orange"}
    others = iter(c for c in colours if c not in ("#7f7f7f", "#1f77b4", "#ff7f0e"))
    colour_of = {r: fixed.get(r) or next(others, "black") for r in rewards}
    for ax, task in zip(axes.flat, tasks):
        task_runs = [r for reward in rewards for r in rows.get((task, reward), [])]
        for reward in rewards:
            for k, run in enumerate(rows.get((task, reward), [])):
                ev = run["evaluations"]
                ax.plot([e["steps"] / 1000 for e in ev], [e["success_rate"] for e in ev], color=colour_of[reward],
                        marker=".", label=LABELS.get(reward, reward) if k == 0 else None)
        ax.set_title(TASKS[task][0].split("/")[1], fontsize=9)
        ax.set_xlim(0, (_steps_label(task, task_runs) if task_runs else TASKS[task][1]) / 1000)
        ax.set_xlabel("env steps (k)")
        ax.grid(alpha=0.3)
    episodes = {r["config"].get("eval_episodes") for cell in rows.values() for r in cell}
    ylabel = f"success rate ({episodes.pop()} episodes)" if len(episodes) == 1 else "success rate"
    for ax in axes[:, 0]:
        ax.set_ylabel(ylabel)
    axes[0, 0].set_ylim(-0.02, 1.02)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
