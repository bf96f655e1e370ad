"""Train a pixel reward (XIRL, TCN or LIFS): videos in, an image reward checkpoint out.

Command line (every field of :class:`ImageTrainConfig` is an option)::

    graphirl-train-image-reward --method xirl --data data/demos/reach/videos --output xirl_reach.safetensors
    graphirl-train-image-reward --method tcn --encoder resnet18 --pretrained-weights resnet18-f37072fd.pth ...

Each iteration samples ``videos_per_batch`` distinct training videos and
``frames_per_video`` frames from each (one random frame in each of that many equal
time segments, in order, as the graph trainer), augments each video with one draw
(:mod:`reward_models.image.frames`) and takes an Adam step on the method's loss
(:mod:`reward_models.image.losses`). Held-out videos are scored every ``eval_every``
iterations (Kendall's tau of nearest-neighbour alignment at stride ``eval_stride``,
as XIRL's evaluation and the graph rewards'). Logs: ``<log_dir>/train_log.csv``.

After training, the goal embedding g (mean last-frame embedding) and the scales
(mean first-frame distance to g, plain and squared) are computed on the clean
training videos. The same config and seed give the same checkpoint.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Sequence

import numpy as np
import torch

from reward_models.checkpoint import DISTANCES, MIN_REWARD_SCALE, library_versions
from reward_models.cli_args import add_arguments, arg, from_arguments, unwritable
from reward_models.data import DataError
from reward_models.evaluate import alignment_scores
from reward_models.image.checkpoint import ImageRewardCheckpoint, save_image_checkpoint
from reward_models.image.encoders import ENCODERS, ImageEncoder, load_torchvision_weights
from reward_models.image.frames import FrameVideo, ImageAugmentConfig, augment_frames, load_videos, to_tensor
from reward_models.image.losses import DEFAULT_TEMPERATURE, METHODS, method_loss
from reward_models.tcc import LOSSES
from reward_models.torch_threads import torch_threads

MAX_THREADS = os.cpu_count() or 1
LOG_NAME = "train_log.csv"


@dataclass
class ImageTrainConfig:
    """Image reward training options; the defaults are XIRL's pretraining settings,
    except the encoder (``small_cnn``: no ImageNet weights here, and CPU-sized)."""

    data: str = arg(help="folder of training videos (searched recursively; failures/ folders left out)")
    method: str = arg("xirl", "xirl (TCC), tcn (time-contrastive) or lifs (DTW-aligned contrastive)", choices=METHODS)
    output: str = arg("image_reward.safetensors", "checkpoint to write")
    heldout_data: str | None = arg(None, "separate folder of held-out videos (default: split them off --data)")
    heldout_fraction: float = arg(0.1, "fraction of the videos held out when --heldout-data is not given "
                                       "(at least 2 if any; 0 for none)")
    exclude: tuple[str, ...] = arg((), "leave out videos under a folder of one of these names (case-insensitive), "
                                       "e.g. an embodiment's")
    encoder: str = arg("small_cnn", "frame encoder trunk (a linear head follows)", choices=ENCODERS)
    pretrained_weights: str | None = arg(None, "resnet18: a torchvision ImageNet weights file to start from "
                                               "(default: random initialisation)")
    embedding_size: int = arg(32, "embedding size (XIRL's 32)")
    image_size: int = arg(112, "frames are resized to this square size (XIRL's 112)")
    load_stride: int = arg(1, "keep every this-many-th frame of each video when reading it (memory)")
    videos_per_batch: int = arg(4, "videos per iteration")
    frames_per_video: int = arg(15, "frames sampled from each video per iteration")
    iterations: int = arg(4000, "training iterations")
    learning_rate: float = arg(1e-5, "Adam learning rate")
    weight_decay: float = arg(1e-4, "Adam weight decay (L2)")
    temperature: float | None = arg(None, "softmax temperature (default: the method's, XIRL's configs: xirl 0.1, "
                                          "tcn 0.1, lifs 1.0)")
    tcc_variant: str = arg("regression", "xirl: TCC variant (XIRL's regression_mse is 'regression')", choices=LOSSES)
    variance_lambda: float = arg(0.001, "xirl: log-variance weight of the regression_variance variant")
    tcc_divide_by_dim: bool = arg(True, "xirl: divide TCC distances by the embedding size (XIRL's code)")
    augment: ImageAugmentConfig = arg(help="per-video image augmentation", factory=ImageAugmentConfig)
    distance: str = arg("l2", "default distance form stored in the checkpoint", choices=DISTANCES)
    eval_every: int = arg(500, "score the held-out videos every this many iterations (0: only at the end)")
    eval_stride: int = arg(3, "frame stride of the held-out alignment scores (XIRL's 3)")
    eval_max_pairs: int = arg(200, "score at most this many held-out video pairs (seeded subset), 0: all")
    seed: int = arg(0, "seed of the initial weights, the split, the sampling and the augmentation")
    threads: int = arg(1, "torch CPU threads while training, 0: torch's choice")
    log_dir: str | None = arg(None, "folder for train_log.csv (default: the output path without its suffix, then _logs)")
    progress: bool = arg(True, "show a progress bar")
    overwrite: bool = arg(False, "replace an existing --output checkpoint and an earlier run's log")

    @property
    def log_path(self) -> Path:
        output = Path(self.output)
        return Path(self.log_dir) if self.log_dir else output.with_name(output.stem + "_logs")

    @property
    def method_temperature(self) -> float:
        return DEFAULT_TEMPERATURE[self.method] if self.temperature is None else self.temperature

    def validate(self) -> None:
        finite = math.isfinite
        checks = [
            (self.method in METHODS, f"method must be one of {METHODS}, got {self.method!r}"),
            (self.encoder in ENCODERS, f"encoder must be one of {ENCODERS}, got {self.encoder!r}"),
            (self.pretrained_weights is None or self.encoder == "resnet18",
             f"pretrained_weights are torchvision ResNet-18 weights: they need encoder resnet18, not {self.encoder!r}"),
            (self.pretrained_weights is None or Path(self.pretrained_weights).is_file(),
             f"pretrained_weights file {self.pretrained_weights} does not exist"),
            (bool(self.data), "data must name a folder of videos"),
            (bool(self.output), "output must name the checkpoint file to write"),
            (not Path(self.output).is_dir(), f"output {self.output} is a directory; name the checkpoint file"),
            (self.overwrite or not Path(self.output).exists(),
             f"output {self.output} exists; pass --overwrite (overwrite=True) to replace it"),
            (self.iterations >= 1, f"iterations must be >= 1, got {self.iterations}"),
            (self.embedding_size >= 1, f"embedding_size must be >= 1, got {self.embedding_size}"),
            (32 <= self.image_size <= 512, f"image_size must be from 32 to 512, got {self.image_size}"),
            (self.load_stride >= 1, f"load_stride must be >= 1, got {self.load_stride}"),
            (self.videos_per_batch >= 2, f"videos_per_batch must be >= 2, got {self.videos_per_batch}"),
            (self.frames_per_video >= (6 if self.method == "tcn" else 2),
             f"frames_per_video must be >= {6 if self.method == 'tcn' else 2} for {self.method} "
             f"(tcn: negatives are more than 4 frames away), got {self.frames_per_video}"),
            (0.0 <= self.heldout_fraction < 1.0, f"heldout_fraction must be in [0, 1), got {self.heldout_fraction}"),
            (finite(self.learning_rate) and self.learning_rate > 0, f"learning_rate must be > 0, got {self.learning_rate}"),
            (finite(self.weight_decay) and self.weight_decay >= 0, f"weight_decay must be >= 0, got {self.weight_decay}"),
            (self.temperature is None or (finite(self.temperature) and self.temperature > 0),
             f"temperature must be > 0, got {self.temperature}"),
            (self.tcc_variant in LOSSES, f"tcc_variant must be one of {LOSSES}, got {self.tcc_variant!r}"),
            (finite(self.variance_lambda) and self.variance_lambda >= 0,
             f"variance_lambda must be >= 0, got {self.variance_lambda}"),
            (self.distance in DISTANCES, f"distance must be one of {DISTANCES}, got {self.distance!r}"),
            (self.eval_every >= 0, f"eval_every must be >= 0, got {self.eval_every}"),
            (self.eval_stride >= 1, f"eval_stride must be >= 1, got {self.eval_stride}"),
            (self.eval_max_pairs >= 0, f"eval_max_pairs must be >= 0, got {self.eval_max_pairs}"),
            (0 <= self.threads <= MAX_THREADS, f"threads must be from 0 to {MAX_THREADS}, got {self.threads}"),
            (0 <= self.seed < 2**63, f"seed must be from 0 to 2**63 - 1, got {self.seed}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"invalid image training config: {message}")
        for what, problem in (("output", unwritable(self.output)),
                              ("log folder (log_dir)", unwritable(self.log_path, folder=True))):
            if problem:
                raise ValueError(f"invalid image training config: {what}: {problem}")
        if (self.log_path / LOG_NAME).exists() and not self.overwrite:
            raise ValueError(f"invalid image training config: {self.log_path / LOG_NAME} is an earlier run's log; "
                             f"pass --overwrite (overwrite=True) to replace it, or another --log-dir")


def sample_frame_indices(num_frames: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` sorted indices, one uniformly inside each of ``count`` equal segments."""
    edges = np.linspace(0.0, num_frames, count + 1)
    picks = edges[:-1] + rng.random(count) * (edges[1:] - edges[:-1])
    return np.minimum(picks.astype(np.int64), num_frames - 1)


def _excluded(video: FrameVideo, exclude: Sequence[str]) -> bool:
    folders = {p.lower() for p in PurePosixPath(video.name).parts[:-1]}
    return any(e.lower() in folders for e in exclude)


def split_videos(videos: list[FrameVideo], fraction: float, rng: np.random.Generator, min_train: int):
    """(train, heldout): a seeded random ``fraction`` held out (at least 2 if any), leaving ``min_train``."""
    count = int(round(fraction * len(videos)))
    if fraction > 0:
        count = min(max(count, 2), len(videos) - min_train)
    if count < 2:
        return list(videos), []
    held = set(rng.permutation(len(videos))[:count].tolist())
    return [v for i, v in enumerate(videos) if i not in held], [v for i, v in enumerate(videos) if i in held]


def embed_frames(encoder: ImageEncoder, frames: np.ndarray, batch: int = 64) -> np.ndarray:
    """Embeddings of uint8 frames ``(T, S, S, 3)`` in eval mode, ``batch`` frames at a time."""
    encoder.eval()
    out = []
    with torch.inference_mode():
        for start in range(0, len(frames), batch):
            out.append(encoder(to_tensor(frames[start:start + batch])).numpy())
    return np.concatenate(out) if out else np.zeros((0, encoder.embedding_size), np.float32)


def goal_and_scales(encoder: ImageEncoder, videos: Sequence[FrameVideo]) -> tuple[torch.Tensor, dict[str, float]]:
    """g: mean last-frame embedding; scales: mean first-frame distance to g (plain, squared)."""
    first = embed_frames(encoder, np.stack([v.frames[0] for v in videos])).astype(np.float64)
    last = embed_frames(encoder, np.stack([v.frames[-1] for v in videos])).astype(np.float64)
    goal = last.mean(0)
    squared = ((first - goal) ** 2).sum(1)
    scales = {"l2": float(np.sqrt(squared).mean()), "squared": float(squared.mean())}
    if min(scales.values()) < MIN_REWARD_SCALE:
        raise RuntimeError(f"the first frames embed at the goal (scales {scales}): the embedding collapsed; "
                           "try another learning rate or more iterations")
    return torch.from_numpy(goal.astype(np.float32)), scales


class ImageTrainer:
    """Encoder, optimiser and batch sampling of one training run."""

    def __init__(self, config: ImageTrainConfig, videos: list[FrameVideo], rng: np.random.Generator):
        self.config, self.videos, self.rng = config, videos, rng
        torch.manual_seed(config.seed)
        self.encoder = ImageEncoder(config.encoder, config.embedding_size, config.image_size)
        if config.pretrained_weights:
            load_torchvision_weights(self.encoder, config.pretrained_weights)
        self.optimizer = torch.optim.Adam(self.encoder.parameters(), lr=config.learning_rate,
                                          weight_decay=config.weight_decay)

    def sample_batch(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Augmented frames ``(B, T, 3, S, S)`` and their normalised times ``(B, T)``."""
        cfg = self.config
        chosen = self.rng.choice(len(self.videos), size=cfg.videos_per_batch, replace=False)
        images, times = [], []
        for index in chosen:
            video = self.videos[index]
            frames = sample_frame_indices(video.num_frames, cfg.frames_per_video, self.rng)
            images.append(augment_frames(to_tensor(video.frames[frames]), self.rng, cfg.augment))
            times.append(frames / max(video.num_frames - 1, 1))
        return torch.stack(images), torch.from_numpy(np.stack(times).astype(np.float32))

    def step(self) -> float:
        cfg = self.config
        self.encoder.train()
        images, times = self.sample_batch()
        batch, frames = images.shape[:2]
        embeddings = self.encoder(images.flatten(0, 1)).reshape(batch, frames, -1)
        loss = method_loss(cfg.method, embeddings, times, temperature=cfg.method_temperature,
                           tcc_variant=cfg.tcc_variant, variance_lambda=cfg.variance_lambda,
                           tcc_divide_by_dim=cfg.tcc_divide_by_dim)
        value = float(loss.detach())
        if not math.isfinite(value):
            raise RuntimeError(f"{cfg.method} loss became {value}; try a lower learning rate")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return value

    def score(self, videos: Sequence[FrameVideo]) -> dict:
        stride = self.config.eval_stride
        embedded = [embed_frames(self.encoder, v.frames[::stride]) for v in videos]
        return alignment_scores(embedded, max_pairs=self.config.eval_max_pairs or None, seed=self.config.seed)


def _load(config: ImageTrainConfig, rng: np.random.Generator) -> tuple[list[FrameVideo], list[FrameVideo], int]:
    videos = load_videos(config.data, config.image_size, config.load_stride)
    kept = [v for v in videos if not _excluded(v, config.exclude)]
    if not kept:
        raise DataError(f"{config.data}: every one of its {len(videos)} videos is excluded by {list(config.exclude)}")
    if config.heldout_data:
        train_videos = kept
        heldout = [v for v in load_videos(config.heldout_data, config.image_size, config.load_stride)
                   if not _excluded(v, config.exclude)]
    else:
        train_videos, heldout = split_videos(kept, config.heldout_fraction, rng, config.videos_per_batch)
    if len(train_videos) < config.videos_per_batch:
        raise DataError(f"{config.data}: {len(train_videos)} training videos, fewer than videos_per_batch "
                        f"{config.videos_per_batch}")
    short = [v.name for v in heldout if len(range(0, v.num_frames, config.eval_stride)) < 2]
    if short:
        raise DataError(f"held-out videos {short[:3]} keep fewer than 2 frames at eval_stride {config.eval_stride}")
    return train_videos, heldout, len(videos) - len(kept)


def _portable_config(config: ImageTrainConfig) -> dict:
    values = dataclasses.asdict(config)
    values["data"] = Path(config.data).name
    values["heldout_data"] = Path(config.heldout_data).name if config.heldout_data else None
    values["pretrained_weights"] = Path(config.pretrained_weights).name if config.pretrained_weights else None
    for local in ("output", "log_dir", "progress", "threads", "overwrite"):
        values.pop(local)
    return values


def train(config: ImageTrainConfig) -> Path:
    """Train as ``config`` says; return the path of the written checkpoint."""
    config.validate()
    with torch_threads(config.threads):
        return _train(config)


def _train(config: ImageTrainConfig) -> Path:
    from tqdm.auto import tqdm

    rng = np.random.default_rng(config.seed)
    train_videos, heldout, excluded = _load(config, rng)
    trainer = ImageTrainer(config, train_videos, rng)
    log_dir = config.log_path
    log_dir.mkdir(parents=True, exist_ok=True)
    if config.progress:
        print(f"{config.method} ({config.encoder}): {len(train_videos)} training videos, {len(heldout)} held out"
              + (f", {excluded} excluded" if excluded else "") + f"; log in {log_dir / LOG_NAME}", file=sys.stderr)
    history: list[dict] = []
    start = time.perf_counter()
    fields = ("iteration", "loss", "seconds", "heldout_kendall_tau", "heldout_cycle_consistency")
    with open(log_dir / LOG_NAME, "w", newline="") as handle:
        log = csv.DictWriter(handle, fieldnames=fields)
        log.writeheader()

        def evaluate_heldout(iteration: int, loss: float | None) -> dict:
            scores = trainer.score(heldout)
            row = {"iteration": iteration, "loss": loss, "seconds": round(time.perf_counter() - start, 3),
                   "heldout_kendall_tau": scores["kendall_tau"], "heldout_cycle_consistency": scores["cycle_consistency"]}
            history.append(row)
            log.writerow(row)
            return row

        last = evaluate_heldout(0, None) if heldout else {}
        loss = float("nan")
        bar = tqdm(range(1, config.iterations + 1), disable=not config.progress, desc=config.method, unit="it",
                   dynamic_ncols=True)
        try:
            for iteration in bar:
                loss = trainer.step()
                if heldout and ((config.eval_every and iteration % config.eval_every == 0)
                                or iteration == config.iterations):
                    last = evaluate_heldout(iteration, loss)
                else:
                    log.writerow({"iteration": iteration, "loss": loss,
                                  "seconds": round(time.perf_counter() - start, 3)})
                if iteration % 10 == 0 or iteration == config.iterations:
                    postfix = {"loss": f"{loss:.4f}"}
                    if last.get("heldout_kendall_tau") is not None:
                        postfix["tau"] = f"{last['heldout_kendall_tau']:.3f}"
                    bar.set_postfix(postfix, refresh=False)
        finally:
            bar.close()
    seconds = time.perf_counter() - start
    goal, scales = goal_and_scales(trainer.encoder, train_videos)
    provenance = {
        "training": {
            "config": _portable_config(config),
            "final_loss": loss,
            "seconds": round(seconds, 2),
            "iterations_per_second": round(config.iterations / seconds, 3),
            "heldout_kendall_tau": last.get("heldout_kendall_tau"),
            "heldout_cycle_consistency": last.get("heldout_cycle_consistency"),
            "heldout_history": [{k: r[k] for k in ("iteration", "heldout_kendall_tau", "heldout_cycle_consistency")}
                                for r in history],
        },
        "data": {
            "name": Path(config.data).name,
            "train_videos": [v.name for v in train_videos],
            "heldout_videos": [v.name for v in heldout],
            "excluded": excluded,
        },
        "versions": library_versions(),
    }
    checkpoint = ImageRewardCheckpoint(encoder=trainer.encoder, goal_embedding=goal, scale=scales,
                                       method=config.method, default_distance=config.distance, provenance=provenance)
    return save_image_checkpoint(config.output, checkpoint)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="graphirl-train-image-reward",
                                     description="Train a pixel reward baseline (XIRL, TCN or LIFS) from videos.")
    add_arguments(parser, ImageTrainConfig)
    args = parser.parse_args(argv)
    try:
        path = train(from_arguments(ImageTrainConfig, args))
    except (ValueError, RuntimeError) as exc:  # DataError, CheckpointError are ValueErrors
        print(f"graphirl-train-image-reward: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"graphirl-train-image-reward: error: {exc}", file=sys.stderr)
        return 1
    from reward_models.image.checkpoint import read_image_metadata

    meta = read_image_metadata(path)
    training, data = meta["training"], meta["data"]
    tau = training.get("heldout_kendall_tau")
    print(f"wrote {path} ({meta['method']}, {meta['model']['name']}; {len(data['train_videos'])} training videos, "
          f"{len(data['heldout_videos'])} held out; final loss {training['final_loss']:.4f}"
          + (f", held-out Kendall's tau {tau:.3f}" if tau is not None else ", no held-out videos")
          + f", {training['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
