"""Scoring a learned reward without RL: alignment, cycle consistency, reward curves.

Metrics (computed on the successful videos; failed episodes only enter the reward
curves and plots):

- ``kendall_tau``: for every ordered pair (i, j) of videos, embed every
  ``stride``-th frame, find each frame of i's nearest neighbour (L2) in j, and take
  Kendall's tau-b of those neighbour indices against time; the mean over pairs.
  1 means perfectly monotone alignment. A pair whose neighbours are all one frame
  (tau undefined) counts as 0.
- ``cycle_consistency``: the fraction of frames of i that come back within
  ``tolerance`` (1) strided frames after the hops i -> j -> i; mean over pairs.
- ``progress_correlation``: per distance form, the mean over videos of Pearson's r
  between the reward and normalised time t / (T - 1). Rank statistics are the same
  for both forms; this says which one is closer to linear in progress.
- ``reward_curves``: mean and std of the reward over normalised time (resampled to
  ``curve_points`` points), for successful and failed episodes.

Command line::

    graphirl-eval-reward reward.safetensors --data demos/ --out eval/
    graphirl-eval-reward reward.safetensors --data demos/ --split all --episodes rollouts/

writes ``metrics.json``, ``reward_success.png``, ``reward_failure.png`` (when
failed episodes are given) and ``reward_mean.png`` into ``--out``. The Python
entry is :func:`evaluate`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from reward_models.data import BoxVideo, DataError, load_dataset
from reward_models.extras import command
from reward_models.shipped import command_line_path
from reward_models.splits import heldout_videos  # noqa: F401  (also imported from here)

Embedder = Callable[[np.ndarray, np.ndarray], np.ndarray]


# --------------------------------------------------------------------------- alignment


def kendall_tau(x: np.ndarray, y: np.ndarray) -> float:
    """Kendall's tau-b of two sequences (ties handled); 0.0 where it is undefined."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = len(x)
    if n < 2 or len(y) != n:
        return 0.0
    upper = np.triu_indices(n, k=1)
    sx = np.sign(x[:, None] - x[None, :])[upper]
    sy = np.sign(y[:, None] - y[None, :])[upper]
    denominator = np.sqrt(np.count_nonzero(sx) * np.count_nonzero(sy))
    if denominator == 0:
        return 0.0
    return float((sx * sy).sum() / denominator)


def nearest_neighbours(query: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Index in ``reference`` (S, E) of each row of ``query`` (T, E)'s nearest neighbour."""
    squared = (query**2).sum(1)[:, None] + (reference**2).sum(1)[None, :] - 2.0 * query @ reference.T
    return squared.argmin(1)


def check_alignable(videos: Sequence[BoxVideo], stride: int, where: str, stride_label: str = "stride ") -> None:
    """Raise a DataError naming the first video that keeps fewer than the 2 frames
    alignment needs at this frame stride (:func:`alignment_scores` can name only its index)."""
    for video in videos:
        if len(range(0, video.num_frames, stride)) < 2:
            raise DataError(f"{where}: video {video.name or '(unnamed)'} has {video.num_frames} frames, and "
                            f"alignment needs 2" + (f" ({stride_label}{stride} keeps 1 of them; use a smaller one)"
                                                     if video.num_frames >= 2 else ""))


def alignment_scores(
    embeddings: Sequence[np.ndarray], tolerance: int = 1, max_pairs: int | None = None, seed: int = 0
) -> dict:
    """Mean Kendall's tau and cycle consistency over ordered pairs of embedded videos.

    ``embeddings`` holds one ``(T_i, E)`` array per video (already strided). With
    ``max_pairs``, a seeded random subset of the pairs is scored.
    """
    if max_pairs is not None and max_pairs < 1:
        raise ValueError(f"max_pairs must be >= 1 (or None for all pairs), got {max_pairs}")
    short = [k for k, e in enumerate(embeddings) if len(e) < 2]
    if short:  # one frame aligns with itself whatever the encoder: a perfect, meaningless score
        raise ValueError(f"alignment needs at least 2 frames per video; video {short[0]} has "
                         f"{len(embeddings[short[0]])} (after the frame stride: use a smaller stride)")
    pairs = [(i, j) for i in range(len(embeddings)) for j in range(len(embeddings)) if i != j]
    if not pairs:
        return {"kendall_tau": None, "cycle_consistency": None, "num_pairs": 0}
    if max_pairs is not None and len(pairs) > max_pairs:
        chosen = np.random.default_rng(seed).choice(len(pairs), size=max_pairs, replace=False)
        pairs = [pairs[k] for k in sorted(chosen)]
    embeddings = [np.asarray(e, dtype=np.float64) for e in embeddings]
    taus, cycles = [], []
    for i, j in pairs:
        forward = nearest_neighbours(embeddings[i], embeddings[j])
        backward = nearest_neighbours(embeddings[j], embeddings[i])
        taus.append(kendall_tau(np.arange(len(forward)), forward))
        returned = backward[forward]
        cycles.append(np.mean(np.abs(returned - np.arange(len(forward))) <= tolerance))
    return {"kendall_tau": float(np.mean(taus)), "cycle_consistency": float(np.mean(cycles)), "num_pairs": len(pairs)}


def embed_videos(embed: Embedder, videos: Sequence[BoxVideo], stride: int = 1) -> list[np.ndarray]:
    """Embeddings of every ``stride``-th frame of each video, via ``embed(boxes, mask)``."""
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    return [embed(v.boxes[::stride], v.mask[::stride]) for v in videos]


def encoder_embedder(encoder) -> Embedder:
    """An :data:`Embedder` around a bare encoder module (used during training)."""
    import torch

    from reward_models.features import graph_features

    def embed(boxes: np.ndarray, mask: np.ndarray) -> np.ndarray:
        features = torch.from_numpy(graph_features(boxes, mask))
        with torch.inference_mode():
            return encoder(features, torch.from_numpy(np.asarray(mask, dtype=bool))).numpy()

    return embed


# --------------------------------------------------------------------------- reward curves


def resample_curve(values: np.ndarray, num_points: int) -> np.ndarray:
    """A curve over normalised time [0, 1] at ``num_points`` evenly spaced points."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) == 1:
        return np.full(num_points, values[0])
    return np.interp(np.linspace(0.0, 1.0, num_points), np.linspace(0.0, 1.0, len(values)), values)


def progress_correlation(curves: Sequence[np.ndarray]) -> float | None:
    """Mean Pearson r between each reward curve and normalised time (videos > 2 frames).

    A flat curve tracks no progress and counts as 0 (as an undefined tau does): left
    out, a reward flat on most videos would score as well as its few rising ones.
    """
    rs = []
    for curve in curves:
        curve = np.asarray(curve, dtype=np.float64)
        if len(curve) < 3:
            continue
        flat = np.ptp(curve) <= 1e-6 * max(1.0, float(np.abs(curve).max()))  # float32 noise is flat too
        rs.append(0.0 if flat else np.corrcoef(np.linspace(0.0, 1.0, len(curve)), curve)[0, 1])
    return float(np.mean(rs)) if rs else None


def _curve_summary(curves: Sequence[np.ndarray], num_points: int) -> dict | None:
    if not curves:
        return None
    stacked = np.stack([resample_curve(c, num_points) for c in curves])
    return {
        "num_episodes": len(curves),
        "time": np.linspace(0.0, 1.0, num_points).round(6).tolist(),
        "mean": stacked.mean(0).tolist(),
        "std": stacked.std(0).tolist(),
        "first_reward_mean": float(np.mean([c[0] for c in curves])),
        "last_reward_mean": float(np.mean([c[-1] for c in curves])),
    }


# --------------------------------------------------------------------------- evaluation


@dataclass
class EvalResult:
    num_success: int
    num_failure: int
    stride: int
    distance: str
    kendall_tau: float | None
    cycle_consistency: float | None
    num_pairs: int
    progress_correlation: dict
    reward_curves: dict
    plots: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        def fmt(value):
            return "n/a" if value is None else f"{value:.3f}"

        lines = [
            f"videos: {self.num_success} successful, {self.num_failure} failed (stride {self.stride})",
            f"Kendall's tau (NN alignment): {fmt(self.kendall_tau)} over {self.num_pairs} pairs",
            f"cycle consistency (+-1 frame): {fmt(self.cycle_consistency)}",
            "reward vs progress, Pearson r: "
            + ", ".join(f"{k} {fmt(v)}" for k, v in self.progress_correlation.items()),
        ]
        for kind, curve in self.reward_curves.items():
            if curve:
                lines.append(
                    f"{kind} reward ({self.distance}): first {curve['first_reward_mean']:.3f}, "
                    f"last {curve['last_reward_mean']:.3f} (mean of {curve['num_episodes']})"
                )
        return "\n".join(lines)


def evaluate(
    reward,
    videos: Sequence[BoxVideo],
    *,
    stride: int = 3,
    out_dir: str | os.PathLike | None = None,
    max_pairs: int | None = None,
    curve_points: int = 50,
    seed: int = 0,
) -> EvalResult:
    """Score ``reward`` (a :class:`~reward_models.reward.LearnedReward` or checkpoint path) on ``videos``.

    With ``out_dir``, also writes ``metrics.json`` and the PNG plots there.
    """
    from reward_models.reward import LearnedReward

    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    if max_pairs is not None and max_pairs < 1:
        raise ValueError(f"max_pairs must be >= 1 (or None for all pairs), got {max_pairs}")
    if not isinstance(reward, LearnedReward):
        reward = LearnedReward.load(reward)
    videos = [v.select_nodes(reward.node_names) for v in videos]
    if not videos:
        raise DataError("evaluate: no videos to evaluate")
    successes = [v for v in videos if v.success]
    failures = [v for v in videos if not v.success]
    check_alignable(successes, stride, "evaluate")
    embeddings = {kind: [reward.embed(v.boxes, v.mask) for v in group]
                  for kind, group in (("success", successes), ("failure", failures))}

    scores = alignment_scores([e[::stride] for e in embeddings["success"]], max_pairs=max_pairs, seed=seed)
    correlation = {
        distance: progress_correlation([reward.rewards_from_embeddings(e, distance) for e in embeddings["success"]])
        for distance in ("l2", "squared")
    }
    curves = {kind: [reward.rewards_from_embeddings(e) for e in group] for kind, group in embeddings.items()}
    result = EvalResult(
        num_success=len(successes),
        num_failure=len(failures),
        stride=stride,
        distance=reward.distance,
        kendall_tau=scores["kendall_tau"],
        cycle_consistency=scores["cycle_consistency"],
        num_pairs=scores["num_pairs"],
        progress_correlation=correlation,
        reward_curves={kind: _curve_summary(c, curve_points) for kind, c in curves.items()},
    )
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        result.plots = [str(p) for p in plot_rewards(successes, failures, curves, result, out_dir)]
        (out_dir / "metrics.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    return result


def plot_rewards(
    successes: Sequence[BoxVideo],
    failures: Sequence[BoxVideo],
    curves: dict[str, list[np.ndarray]],
    result: EvalResult,
    out_dir: Path,
    max_episodes: int = 6,
) -> list[Path]:
    """Reward-against-time PNGs like the paper's Appendix A, plus the mean curve."""
    from matplotlib.figure import Figure  # no pyplot: no global backend or state

    written = []
    all_values = np.concatenate([c for group in curves.values() for c in group])
    low = min(float(all_values.min()), -1.0) - 0.05
    for kind, group in (("success", successes), ("failure", failures)):
        path = out_dir / f"reward_{kind}.png"
        if not group:
            path.unlink(missing_ok=True)  # an earlier evaluation's, which metrics.json would not list
            continue
        shown = list(zip(group, curves[kind]))[:max_episodes]
        columns = min(3, len(shown))
        rows = (len(shown) + columns - 1) // columns
        fig = Figure(figsize=(4.0 * columns, 2.8 * rows), layout="constrained")
        axes = fig.subplots(rows, columns, squeeze=False).ravel()
        for ax, (video, curve) in zip(axes, shown):
            steps = np.arange(len(curve))
            x, label = (steps / video.fps, "time (s)") if video.fps else (steps, "frame")
            ax.plot(x, curve, color="tab:green" if kind == "success" else "tab:red")
            ax.set_title(video.name or kind, fontsize=9)
            ax.set_xlabel(label)
            ax.set_ylabel("reward")
            ax.set_ylim(low, 0.05)
            ax.grid(alpha=0.3)
        for ax in axes[len(shown):]:
            ax.set_visible(False)
        outcome = "successful" if kind == "success" else "failed"
        fig.suptitle(f"learned reward ({result.distance}) on {outcome} episodes")
        fig.savefig(path, dpi=100)
        written.append(path)

    fig = Figure(figsize=(5.0, 3.5), layout="constrained")
    ax = fig.subplots()
    for kind, color in (("success", "tab:green"), ("failure", "tab:red")):
        summary = result.reward_curves.get(kind)
        if not summary:
            continue
        t, mean, std = (np.asarray(summary[k]) for k in ("time", "mean", "std"))
        ax.plot(t, mean, color=color, label=f"{kind} (n={summary['num_episodes']})")
        ax.fill_between(t, mean - std, mean + std, color=color, alpha=0.2)
    ax.set_xlabel("normalised time")
    ax.set_ylabel("reward")
    ax.set_title(f"mean learned reward ({result.distance}), +- 1 std")
    ax.grid(alpha=0.3)
    ax.legend()
    path = out_dir / "reward_mean.png"
    fig.savefig(path, dpi=100)
    written.append(path)
    return written


# --------------------------------------------------------------------------- command line


@command("graphirl-eval-reward")
def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="graphirl-eval-reward", description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", help="reward checkpoint (.safetensors) written by graphirl-train-reward, or "
                                           "the name of a shipped reward (xarm_push, say)")
    parser.add_argument("--data", required=True, help="directory of videos (.npz) or one split of the bboxes/ layout")
    parser.add_argument(
        "--split",
        choices=("heldout", "all"),
        default="heldout",
        help="'heldout': the videos the training run held out (found in --data); 'all': every video in --data",
    )
    parser.add_argument("--episodes", action="append", default=[], help="extra directory of episodes (e.g. failed rollouts); repeatable")
    parser.add_argument("--out", default=None, help="directory for metrics.json and the PNG plots")
    parser.add_argument("--stride", type=int, default=3, help="frame stride for alignment (default: 3)")
    parser.add_argument("--distance", choices=("l2", "squared"), default=None, help="distance form (default: the checkpoint's)")
    parser.add_argument("--max-pairs", type=int, default=None, help="score at most this many video pairs (seeded subset)")
    args = parser.parse_args(argv)
    if args.stride < 1:
        parser.error(f"--stride must be >= 1, got {args.stride}")
    if args.max_pairs is not None and args.max_pairs < 1:
        parser.error(f"--max-pairs must be >= 1, got {args.max_pairs}")

    from reward_models.checkpoint import CheckpointError
    from reward_models.cli_args import unwritable
    from reward_models.reward import LearnedReward, NonFiniteError

    problem = args.out and unwritable(args.out, folder=True)
    if problem:
        parser.error(f"--out: {problem}")
    try:
        checkpoint = command_line_path(args.checkpoint)
    except FileNotFoundError as exc:
        parser.error(str(exc))
    try:
        reward = LearnedReward.load(checkpoint, distance=args.distance)
        videos = load_dataset(args.data, node_names=reward.node_names)
        if args.split == "heldout":
            videos = heldout_videos(reward.checkpoint.provenance, videos, checkpoint)
        for directory in args.episodes:
            videos = videos + load_dataset(directory, node_names=reward.node_names)
        result = evaluate(reward, videos, stride=args.stride, out_dir=args.out, max_pairs=args.max_pairs)
    except (DataError, CheckpointError, NonFiniteError) as exc:
        print(f"graphirl-eval-reward: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"graphirl-eval-reward: error: {exc}", file=sys.stderr)
        return 1
    print(result.summary())
    if args.out:
        print(f"wrote {Path(args.out) / 'metrics.json'} and {len(result.plots)} plots")
    return 0


if __name__ == "__main__":
    sys.exit(main())
