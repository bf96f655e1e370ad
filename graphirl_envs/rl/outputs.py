"""A SAC run's output folder: holding it, ``config.json`` with the reward used, the
metrics files, the learning-curve plot and the closing list of what was written."""

from __future__ import annotations

import contextlib
import csv
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Iterator

from graphirl_envs import pretrained
from reward_models.checkpoint import read_metadata

if TYPE_CHECKING:
    from graphirl_envs.rl.options import SACArgs

RUN_FILES = ("config.json", "metrics.json", "metrics.csv", "learning_curve.png", "eval.mp4", "policy.safetensors")
# What each of a run's files holds, as the command reports them.
RUN_FILE_CONTENTS = {
    "config.json": "the run's settings and the reward it trained with",
    "metrics.json": "the evaluations (the learning curve) with the settings",
    "metrics.csv": "the evaluations as a table",
    "learning_curve.png": "success rate against env steps",
    "policy.safetensors": "the final actor's weights (graphirl_envs.rl.SavedPolicy runs a state policy)",
    "eval.mp4": "episodes of the final policy",
}


@contextlib.contextmanager
def run_folder(out: Path) -> Iterator[None]:
    """Hold ``out`` for one run: a second run started on it meanwhile is refused, and an
    earlier run's files are removed first, so that none is read beside this run's
    (a policy of another task under this run's config.json, say) if it stops early."""
    from reward_models.run_lock import hold_output  # filelock: the train extra

    out.mkdir(parents=True, exist_ok=True)
    with hold_output(out / ".train_sac.lock", f"SAC output folder {out}", "give this run another --out"):
        for name in RUN_FILES:
            (out / name).unlink(missing_ok=True)
        yield


def reward_used(args: SACArgs, env) -> dict:
    """The reward a run trains with, for config.json: the env's own, or the learned one's
    checkpoint (shipped name or absolute path), weights checksum and distance form."""
    if args.reward == "env":
        return {"kind": "env"}
    task = env.unwrapped
    if args.reward == "image":
        from graphirl_envs.image_wrappers import default_image_name
        from reward_models.image.checkpoint import read_image_metadata

        name, read = args.checkpoint or default_image_name(task), read_image_metadata
    else:
        name, read = args.checkpoint or pretrained.default_name(task), read_metadata
    path = pretrained.resolve(name, task)
    shipped = pretrained.is_shipped_name(name)
    return {"kind": args.reward,
            "checkpoint": name if shipped else str(path.absolute()),
            "shipped": shipped,
            "tensor_sha256": read(path)["tensor_sha256"],
            "distance": env.get_wrapper_attr("reward_model").distance}


def write_config(out: Path, config: dict) -> None:
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")


def write_metrics(out: Path, config: dict, rows: list[dict]) -> None:
    """``metrics.json``: the evaluations so far with the settings (rewritten after each)."""
    (out / "metrics.json").write_text(json.dumps({"config": config, "evaluations": rows}, indent=2) + "\n")


def write_metrics_csv(out: Path, rows: list[dict]) -> None:
    with (out / "metrics.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def plot_curve(rows: list[dict], args: SACArgs, path: Path) -> None:
    """Success rate against env steps, as a png."""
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


def wrote(out: Path, config: dict) -> str:
    """Which of a run's files are in ``out`` and what each holds."""
    reward = config.get("reward_used", {})
    lines = [f"wrote {out}{os.sep}"]
    for name, content in RUN_FILE_CONTENTS.items():
        if (out / name).is_file():
            if name == "config.json" and reward.get("kind") in ("learned", "image"):
                content += f" ({reward['checkpoint']}, weights sha256 {reward['tensor_sha256'][:12]}...)"
            lines.append(f"  {name:<19} {content}")
    return "\n".join(lines)
