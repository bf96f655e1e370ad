"""Train a graph reward with TCC: demonstration boxes in, a reward checkpoint out.

Command line (every field of :class:`TrainConfig` is an option)::

    graphirl-train-reward --data demos/ --output push.safetensors
    python -m reward_models.train --data demos/ --output push.safetensors --model mlp --seed 1

From Python::

    from reward_models.train import TrainConfig, train
    path = train(TrainConfig(data="demos", output="push.safetensors"))

Each iteration samples ``videos_per_batch`` distinct training videos, ``frames_per_video``
frames from each (one random frame in each of that many equal time segments, so the
whole video is covered in order), augments each video with one draw
(:mod:`reward_models.augment`), and takes an Adam step on the all-pairs TCC loss.
Every ``eval_every`` iterations the held-out videos are scored (Kendall's tau and
cycle consistency of nearest-neighbour alignment, stride ``eval_stride``). Logs go to
``<log_dir>/train_log.csv`` and TensorBoard event files in the same folder.

After training, the goal embedding g (mean of the last-frame embeddings) and the
scales (mean first-frame distance to g, plain and squared) are computed on the
clean, un-augmented training videos and saved with the weights
(:mod:`reward_models.checkpoint`). Videos marked ``success: false`` are not used.
The same config and seed give the same checkpoint.

The options and their checks are :mod:`reward_models.train_config`, the held-out split
:mod:`reward_models.splits`, the log :mod:`reward_models.train_log`; their public names
are importable from here too.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from reward_models.extras import needs_extra

with needs_extra("graphirl-train-reward (reward_models.train)"):
    import torch

from reward_models.augment import augment_video
from reward_models.checkpoint import MIN_REWARD_SCALE, RewardCheckpoint, library_versions, save_checkpoint
from reward_models.cli_args import add_arguments, add_renamed_option, from_arguments
from reward_models.data import (MIN_VIDEO_FRAMES, BoxVideo, DataError, dataset_fingerprint, describe_sources,
                                 load_dataset, video_digest)
from reward_models.evaluate import alignment_scores, check_alignable, embed_videos, encoder_embedder
from reward_models.features import graph_features, swap_nodes, swapped_order
from reward_models.models import build_encoder
from reward_models.splits import check_disjoint, episode_key, recorded_episode, split_videos
from reward_models.tcc import tcc_loss
from reward_models.torch_threads import torch_threads
from reward_models.train_config import MAX_THREADS, TrainConfig, hold_run_outputs, portable_config
from reward_models.train_log import TrainLog

# Re-exported: names users and tests import from here.
__all__ = ["MAX_THREADS", "Trainer", "TrainConfig", "check_training_videos", "episode_key", "goal_and_scales",
           "hold_run_outputs", "main", "recorded_episode", "sample_frame_indices", "split_videos", "train"]

def sample_frame_indices(num_frames: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` sorted frame indices, one uniformly inside each of ``count`` equal segments.

    Covers the whole video in order at any length; shorter videos repeat frames.
    """
    edges = np.linspace(0.0, num_frames, count + 1)
    picks = edges[:-1] + rng.random(count) * (edges[1:] - edges[:-1])
    return np.minimum(picks.astype(np.int64), num_frames - 1)


def check_training_videos(videos: Sequence[BoxVideo], where: str) -> None:
    """Refuse videos TCC or the goal embedding cannot use, naming them."""
    short = [v.name for v in videos if v.num_frames < MIN_VIDEO_FRAMES]
    if short:
        raise DataError(f"{where}: videos with fewer than {MIN_VIDEO_FRAMES} frames cannot be aligned: {short[:5]}"
                        + (f" and {len(short) - 5} more" if len(short) > 5 else ""))
    blind = [v.name for v in videos if not v.mask[-1].any()]
    if blind:
        raise DataError(f"{where}: no node is visible in the last frame of {blind[:5]}"
                        + (f" and {len(blind) - 5} more" if len(blind) > 5 else "")
                        + "; the goal embedding is the mean of the last frames")


def _load(config: TrainConfig, rng: np.random.Generator) -> tuple[list[BoxVideo], list[BoxVideo], int]:
    videos = load_dataset(
        config.data,
        node_names=config.node_names or None,
        embodiments=config.embodiments or None,
        exclude_embodiments=config.exclude_embodiments or None,
        max_video_frames=config.max_video_frames,
        max_dataset_frames=config.max_dataset_frames,
    )
    demos = [v for v in videos if v.success]
    skipped = len(videos) - len(demos)
    if not demos:
        raise DataError(f"{config.data}: empty data set: all {len(videos)} videos are marked success: false")
    check_training_videos(demos, config.data)
    detectors = describe_sources(demos)["detector"]
    if len(detectors) > 1:  # may be meant, but a generated set's own folder mixes its two kinds of boxes
        warnings.warn(f"{config.data}: the training videos' boxes come from {len(detectors)} detectors {detectors}; "
                      "a generated set's truth/ folder holds the simulator's boxes, kept only to score its detector: "
                      "point --data at its boxes/ folder to train on detected boxes alone", stacklevel=4)
    if config.heldout_data:
        train_videos = demos
        heldout = [
            v
            for v in load_dataset(
                config.heldout_data,
                node_names=demos[0].node_names,
                embodiments=config.embodiments or None,
                exclude_embodiments=config.exclude_embodiments or None,
                require_filter_matches=False,  # checked on the training data; this may hold one embodiment
                max_video_frames=config.max_video_frames,
                max_dataset_frames=config.max_dataset_frames,
            )
            if v.success
        ]
        check_disjoint(train_videos, heldout, config.data, config.heldout_data)
    else:
        train_videos, heldout = split_videos(demos, config.heldout_fraction, rng, config.videos_per_batch)
    check_alignable(heldout, config.eval_stride, "held-out data", "eval_stride=")  # now, not at the first score
    if len(train_videos) < config.videos_per_batch:
        raise DataError(
            f"{config.data}: {len(train_videos)} training videos, fewer than videos_per_batch="
            f"{config.videos_per_batch}"
        )
    return train_videos, heldout, skipped


@torch.no_grad()
def goal_and_scales(encoder: torch.nn.Module, videos: Sequence[BoxVideo]) -> tuple[torch.Tensor, dict[str, float]]:
    """Goal embedding (mean last-frame embedding) and scales (mean distance of the
    first frames to it), from clean (un-augmented) videos.

    A video's first frame is its first with any node visible: a detector that misses
    everything at the start must not move the scale (an empty graph embeds to 0).
    """
    encoder.eval()

    def embed_frames(indices: Sequence[int]) -> torch.Tensor:
        boxes = np.stack([v.boxes[i] for v, i in zip(videos, indices)])
        mask = np.stack([v.mask[i] for v, i in zip(videos, indices)])
        return encoder(torch.from_numpy(graph_features(boxes, mask)), torch.from_numpy(mask)).double()

    goal = embed_frames([-1] * len(videos)).mean(0)  # check_training_videos: the last frames see something
    firsts = [int(np.flatnonzero(v.mask.any(1))[0]) for v in videos]
    distances = (embed_frames(firsts) - goal).norm(dim=1)
    scales = {"l2": float(distances.mean()), "squared": float(distances.pow(2).mean())}
    if not all(math.isfinite(s) and s >= MIN_REWARD_SCALE for s in scales.values()):
        raise RuntimeError(
            f"first frames are at the goal embedding (scales {scales}): the embedding collapsed or the "
            "videos start where they end; the reward would be undefined"
        )
    return goal.float(), scales


class Trainer:
    """The training loop's state, one :meth:`step` per iteration (also used by the benchmark)."""

    def __init__(self, config: TrainConfig, train_videos: list[BoxVideo], rng: np.random.Generator):
        self.config = config
        self.videos = train_videos
        self.rng = rng
        self.node_names = train_videos[0].node_names
        with torch.random.fork_rng(devices=[]):  # seeded init without touching the caller's RNG
            torch.manual_seed(config.seed)
            self.encoder = build_encoder(config.model, len(self.node_names), config.hidden_size, config.embedding_size)
        self.optimizer = torch.optim.Adam(
            self.encoder.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
        )
        self.swapped_nodes: tuple[int, int] | None = None
        if config.role_swap:
            unknown = [n for n in config.role_swap if n not in self.node_names]
            if unknown:
                raise ValueError(f"role_swap names {unknown}, which are not nodes of the data {list(self.node_names)}")
            first, second = (self.node_names.index(n) for n in config.role_swap)
            self.swapped_nodes = (first, second)

    def sample_batch(self) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """Augmented features ``(B, T, N, F)``, mask ``(B, T, N)`` (None if all visible), times ``(B, T)``."""
        cfg = self.config
        chosen = self.rng.choice(len(self.videos), size=cfg.videos_per_batch, replace=False)
        boxes, masks, times = [], [], []
        for index in chosen:
            video = self.videos[index]
            frames = sample_frame_indices(video.num_frames, cfg.frames_per_video, self.rng)
            b, m = augment_video(video.boxes[frames], video.mask[frames], self.rng, cfg.augment, self.node_names)
            boxes.append(b)
            masks.append(m)
            times.append(frames / max(video.num_frames - 1, 1))
        mask = np.stack(masks)
        features = torch.from_numpy(graph_features(np.stack(boxes), mask))
        times_t = torch.from_numpy(np.stack(times).astype(np.float32))
        return features, (None if mask.all() else torch.from_numpy(mask)), times_t

    def step(self) -> float:
        cfg = self.config
        self.encoder.train()
        features, mask, times = self.sample_batch()
        batch, frames, nodes, size = features.shape
        flat_mask = None if mask is None else mask.reshape(batch * frames, nodes)
        embeddings = self.encoder(features.reshape(batch * frames, nodes, size), flat_mask)
        loss = tcc_loss(
            embeddings.reshape(batch, frames, -1),
            times,
            loss=cfg.loss,
            temperature=cfg.temperature,
            variance_lambda=cfg.variance_lambda,
            divide_by_dim=cfg.tcc_divide_by_dim,
        )
        if self.swapped_nodes is not None:
            loss = loss + cfg.role_swap_weight * self._role_swap_hinge(features, flat_mask, times, embeddings)
        value = float(loss.detach())
        if not math.isfinite(value):  # stop before a NaN step spoils the weights
            raise RuntimeError(f"TCC loss became {value}; try a lower learning rate or a higher temperature")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return value

    def _role_swap_hinge(self, features, flat_mask, times, embeddings) -> torch.Tensor:
        """TCC aligns demonstrations, which never show two nodes trading places, so it
        leaves the interaction network free to ignore which node is which (its MLPs are
        shared by all nodes and it averages over them): Push's reward then paid as much
        for the gripper on the goal beside the cube as for the cube pushed there. This
        hinge asks the embedding of each late frame to be at least as far from the same
        frame with the two nodes exchanged as a video's first frame is from its last
        (the batch mean, not differentiated)."""
        batch, frames, nodes, size = features.shape
        late = times.reshape(-1) >= self.config.role_swap_from
        if not bool(late.any()):
            return embeddings.new_zeros(())
        first, second = self.swapped_nodes
        swapped = swap_nodes(features, first, second).reshape(batch * frames, nodes, size)[late]
        swapped_mask = None if flat_mask is None else flat_mask[:, swapped_order(nodes, first, second)][late]
        distance = (self.encoder(swapped, swapped_mask) - embeddings[late]).norm(dim=-1)
        per_video = embeddings.reshape(batch, frames, -1)
        margin = (per_video[:, 0] - per_video[:, -1]).norm(dim=-1).mean().detach()
        return torch.relu(margin - distance).mean()

    def score(self, videos: Sequence[BoxVideo]) -> dict:
        self.encoder.eval()
        strided = embed_videos(encoder_embedder(self.encoder), videos, self.config.eval_stride)
        return alignment_scores(strided, max_pairs=self.config.eval_max_pairs or None, seed=self.config.seed)


def train(config: TrainConfig) -> Path:
    """Train a reward as ``config`` says; return the path of the written checkpoint.
    Another run on the same output or log folder meanwhile is refused at its start."""
    config.validate()
    with hold_run_outputs(config), torch_threads(config.torch_threads):
        config.validate()  # again under the locks: a run that held them may have written the output since
        return _train(config)


def _train(config: TrainConfig) -> Path:
    from tqdm.auto import tqdm

    rng = np.random.default_rng(config.seed)
    train_videos, heldout, skipped = _load(config, rng)
    trainer = Trainer(config, train_videos, rng)
    output, log_dir = Path(config.output), config.log_path
    logger = TrainLog(log_dir, config.tensorboard)
    if config.progress:
        print(
            f"{len(train_videos)} training videos, {len(heldout)} held out"
            + (f", {skipped} unsuccessful skipped" if skipped else "")
            + f"; nodes {list(trainer.node_names)}; logs in {log_dir}",
            file=sys.stderr,
        )

    history = []
    start = time.perf_counter()

    def evaluate_heldout(iteration: int, loss: float | None) -> dict:
        scores = trainer.score(heldout)
        row = {
            "iteration": iteration,
            "loss": loss,
            "seconds": round(time.perf_counter() - start, 3),
            "heldout_kendall_tau": scores["kendall_tau"],
            "heldout_cycle_consistency": scores["cycle_consistency"],
        }
        history.append(row)
        logger.log(row)
        return row

    last_scores = evaluate_heldout(0, None) if heldout else {}
    loss = float("nan")
    bar = tqdm(range(1, config.iterations + 1), disable=not config.progress, desc="TCC", unit="it", dynamic_ncols=True)
    try:
        for iteration in bar:
            loss = trainer.step()
            if heldout and ((config.eval_every and iteration % config.eval_every == 0) or iteration == config.iterations):
                last_scores = evaluate_heldout(iteration, loss)
            else:
                logger.log({"iteration": iteration, "loss": loss, "seconds": round(time.perf_counter() - start, 3)})
            if iteration % 25 == 0 or iteration == config.iterations:
                postfix = {"loss": f"{loss:.4f}"}
                if last_scores.get("heldout_kendall_tau") is not None:
                    postfix["tau"] = f"{last_scores['heldout_kendall_tau']:.3f}"
                bar.set_postfix(postfix, refresh=False)
    finally:
        bar.close()
        logger.close()
    seconds = time.perf_counter() - start

    goal, scales = goal_and_scales(trainer.encoder, train_videos)
    provenance = {
        "training": {
            "config": portable_config(config),
            "final_loss": loss,
            "seconds": round(seconds, 2),
            "heldout_kendall_tau": last_scores.get("heldout_kendall_tau"),
            "heldout_cycle_consistency": last_scores.get("heldout_cycle_consistency"),
            "heldout_history": [
                {k: row[k] for k in ("iteration", "heldout_kendall_tau", "heldout_cycle_consistency")} for row in history
            ],
        },
        "data": {
            "name": Path(config.data).name,
            "fingerprint": dataset_fingerprint(train_videos),
            "train_videos": [v.name for v in train_videos],
            "heldout_videos": [v.name for v in heldout],
            "heldout_digests": [video_digest(v) for v in heldout],  # evaluation finds them by name, checks these
            "heldout_from": Path(config.heldout_data or config.data).name,  # the directory they were read from
            "skipped_unsuccessful": skipped,
            "sources": describe_sources(train_videos),
        },
        "versions": library_versions(),
    }
    checkpoint = RewardCheckpoint(
        encoder=trainer.encoder,
        goal_embedding=goal,
        scale=scales,
        node_names=trainer.node_names,
        default_distance=config.distance,
        provenance=provenance,
    )
    return save_checkpoint(output, checkpoint)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="graphirl-train-reward",
        description="Train a GraphIRL reward (interaction-network encoder, TCC loss) from box videos.",
    )
    add_arguments(parser, TrainConfig)
    add_renamed_option(parser, "--threads", "--torch-threads", "torch_threads", type=int)
    args = parser.parse_args(argv)
    try:
        config = from_arguments(TrainConfig, args)
        path = train(config)
    except (ValueError, RuntimeError) as exc:  # DataError, CheckpointError are ValueErrors
        print(f"graphirl-train-reward: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # checked before training, but a disk can still fill up
        print(f"graphirl-train-reward: error: {exc}", file=sys.stderr)
        return 1
    from reward_models.checkpoint import read_metadata

    meta = read_metadata(path)
    training, data = meta["training"], meta["data"]
    tau = training.get("heldout_kendall_tau")
    skipped = data.get("skipped_unsuccessful")
    # The split too: with --no-progress nothing else says it.
    print(
        f"wrote {path} ({len(data['train_videos'])} training videos, {len(data['heldout_videos'])} held out"
        + (f", {skipped} unsuccessful skipped" if skipped else "")
        + f"; final loss {training['final_loss']:.4f}"
        + (f", held-out Kendall's tau {tau:.3f}" if tau is not None else ", no held-out videos")
        + f", {training['seconds']:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
