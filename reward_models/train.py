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
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import math
import os
import sys
import time
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Sequence

import numpy as np

from reward_models.extras import needs_extra

with needs_extra("graphirl-train-reward (reward_models.train)"):
    import torch

from reward_models.augment import AugmentConfig, augment_video
from reward_models.checkpoint import DISTANCES, MIN_REWARD_SCALE, RewardCheckpoint, library_versions, save_checkpoint
from reward_models.cli_args import add_arguments, arg, from_arguments, unwritable
from reward_models.data import (MAX_DATASET_FRAMES, MAX_VIDEO_FRAMES, MIN_VIDEO_FRAMES, BoxVideo, DataError,
                                 dataset_fingerprint, describe_sources, load_dataset, video_digest)
from reward_models.evaluate import alignment_scores, check_alignable, embed_videos, encoder_embedder
from reward_models.features import graph_features, swap_nodes, swapped_order
from reward_models.models import ENCODERS, build_encoder
from reward_models.run_lock import hold_output
from reward_models.torch_threads import torch_threads
from reward_models.tcc import LOSSES, tcc_loss

# More torch threads than cores only slow training down, and tens of thousands fail to start.
MAX_THREADS = os.cpu_count() or 1


@dataclass
class TrainConfig:
    """Reward training options; the defaults are the paper's hyperparameters."""

    data: str = arg(help="directory of .npz videos, or one split of the authors' bboxes/ layout")
    output: str = arg("reward.safetensors", "checkpoint to write")
    heldout_data: str | None = arg(None, "separate directory of held-out videos (default: split them off --data)")
    heldout_fraction: float = arg(0.1, "fraction of the videos held out for evaluation when --heldout-data is not "
                                       "given (at least 2, while a batch stays for training; 0 for none)")
    node_names: tuple[str, ...] = arg((), "node order for the model (default: the first video's)")
    embodiments: tuple[str, ...] = arg((), "train only on videos of these embodiments")
    exclude_embodiments: tuple[str, ...] = arg((), "leave out videos of these embodiments")
    model: str = arg("interaction", "frame encoder: the interaction network or the MLP ablation", choices=tuple(ENCODERS))
    hidden_size: int = arg(128, "hidden width of every MLP")
    embedding_size: int = arg(128, "size of the frame embedding psi")
    frames_per_video: int = arg(90, "frames sampled from each video per iteration")
    videos_per_batch: int = arg(2, "videos per iteration (TCC aligns all ordered pairs)")
    iterations: int = arg(12000, "training iterations")
    learning_rate: float = arg(1e-5, "Adam learning rate")
    weight_decay: float = arg(1e-5, "Adam weight decay (L2)")
    temperature: float = arg(0.1, "TCC softmax temperature")
    loss: str = arg("regression", "TCC variant (only regression, the paper's, trains well on box graphs: "
                    "see reward_models.tcc)", choices=LOSSES)
    variance_lambda: float = arg(0.001, "log-variance weight of the regression_variance loss")
    tcc_divide_by_dim: bool = arg(False, "divide TCC distances by the embedding size (TCC/XIRL code) "
                                  "instead of the paper's plain form (its Eq. 3)")
    augment: AugmentConfig = arg(help="per-video box augmentation", factory=AugmentConfig)
    role_swap: tuple[str, ...] = arg((), "two node names, e.g. gripper cube: a hinge pushes the embedding of each late frame "
                                         "away from that of the frame with the two nodes' boxes exchanged (not in the paper)")
    role_swap_weight: float = arg(1.0, "weight of the role-swap hinge")
    role_swap_from: float = arg(0.7, "the hinge covers the frames from this fraction of each video on")
    distance: str = arg("l2", "default distance form stored in the checkpoint (both scales are stored)", choices=DISTANCES)
    eval_every: int = arg(500, "score the held-out videos every this many iterations (0: only at the end)")
    eval_stride: int = arg(3, "frame stride of the held-out alignment scores")
    eval_max_pairs: int = arg(200, "score at most this many held-out video pairs (seeded subset), 0: all")
    seed: int = arg(0, "seed of the initial weights, the split, the sampling and the augmentation")
    threads: int = arg(1, "torch CPU threads while training, 0: torch's choice (the tensors are small: a 2nd thread helps only on an idle machine)")
    log_dir: str | None = arg(None, "folder for train_log.csv and TensorBoard events "
                                    "(default: the output path without its suffix, then _logs)")
    tensorboard: bool = arg(True, "write TensorBoard event files")
    progress: bool = arg(True, "show a progress bar")
    max_video_frames: int = arg(MAX_VIDEO_FRAMES, "refuse a video of more frames (read from the file's headers "
                                                  "before its arrays)")
    max_dataset_frames: int = arg(MAX_DATASET_FRAMES, "refuse a data set of more frames in all (each of --data and "
                                                      "--heldout-data)")
    overwrite: bool = arg(False, "replace an existing --output checkpoint and an earlier run's logs in the log "
                                 "folder (by default both are refused, before training starts)")

    @property
    def log_path(self) -> Path:
        """The folder the logs go to."""
        output = Path(self.output)
        return Path(self.log_dir) if self.log_dir else output.with_name(output.stem + "_logs")

    def validate(self) -> None:
        checks = [
            (self.iterations >= 1, f"iterations must be >= 1, got {self.iterations}"),
            (self.hidden_size >= 1, f"hidden_size must be >= 1, got {self.hidden_size}"),
            (self.embedding_size >= 1, f"embedding_size must be >= 1, got {self.embedding_size}"),
            (math.isfinite(self.variance_lambda) and self.variance_lambda >= 0,
             f"variance_lambda must be a finite number >= 0, got {self.variance_lambda}"),
            (self.eval_max_pairs >= 0, f"eval_max_pairs must be >= 0 (0: all pairs), got {self.eval_max_pairs}"),
            (0 <= self.threads <= MAX_THREADS,
             f"threads must be from 0 (torch's choice) to {MAX_THREADS} (this machine's cores), got {self.threads}"),
            (0 <= self.seed < 2**63, f"seed must be from 0 to 2**63 - 1, got {self.seed}"),
            (bool(self.data), "data must name a folder of videos (an empty path would be the working directory)"),
            (bool(self.output), "output must name the checkpoint file to write, got an empty path"),
            (not Path(self.output).is_dir(), f"output {self.output} is a directory; name the checkpoint file to write"),
            (self.overwrite or not Path(self.output).exists(),
             f"output {self.output} exists; pass --overwrite (overwrite=True) to replace it"),
            (self.videos_per_batch >= 2, f"videos_per_batch must be >= 2 (TCC aligns pairs), got {self.videos_per_batch}"),
            (self.frames_per_video >= 2, f"frames_per_video must be >= 2, got {self.frames_per_video}"),
            (0.0 <= self.heldout_fraction < 1.0, f"heldout_fraction must be in [0, 1), got {self.heldout_fraction}"),
            (math.isfinite(self.learning_rate) and self.learning_rate > 0,
             f"learning_rate must be a finite number > 0, got {self.learning_rate}"),
            (math.isfinite(self.weight_decay) and self.weight_decay >= 0,
             f"weight_decay must be a finite number >= 0, got {self.weight_decay}"),
            (math.isfinite(self.temperature) and self.temperature > 0,
             f"temperature must be a finite number > 0, got {self.temperature}"),
            (self.max_video_frames >= 1, f"max_video_frames must be >= 1, got {self.max_video_frames}"),
            (self.max_dataset_frames >= 1, f"max_dataset_frames must be >= 1, got {self.max_dataset_frames}"),
            (self.eval_every >= 0, f"eval_every must be >= 0, got {self.eval_every}"),
            (self.eval_stride >= 1, f"eval_stride must be >= 1, got {self.eval_stride}"),
            (self.model in ENCODERS, f"model must be one of {sorted(ENCODERS)}, got {self.model!r}"),
            (self.loss in LOSSES, f"loss must be one of {LOSSES}, got {self.loss!r}"),
            (self.distance in DISTANCES, f"distance must be one of {DISTANCES}, got {self.distance!r}"),
            (len(self.role_swap) in (0, 2) and len(set(self.role_swap)) == len(self.role_swap),
             f"role_swap must name two different nodes or none, got {list(self.role_swap)}"),
            (math.isfinite(self.role_swap_weight) and self.role_swap_weight >= 0,
             f"role_swap_weight must be a finite number >= 0, got {self.role_swap_weight}"),
            (0.0 <= self.role_swap_from <= 1.0, f"role_swap_from must be in [0, 1], got {self.role_swap_from}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"invalid training config: {message}")
        self._check_outputs()

    def _check_outputs(self) -> None:
        """Refuse, before any training, outputs that cannot be written and earlier logs
        this run would replace (as an existing checkpoint is)."""
        for what, problem in (("output", unwritable(self.output)),
                              ("log folder (log_dir)", unwritable(self.log_path, folder=True))):
            if problem:
                raise ValueError(f"invalid training config: {what}: {problem}")
        earlier = sorted(p.name for p in _Logger.files_in(self.log_path))
        if earlier and not self.overwrite:
            # A run that failed leaves its logs too; with no checkpoint there, --overwrite replaces only them.
            raise ValueError(
                f"invalid training config: log folder {self.log_path} holds {len(earlier)} files of an earlier run "
                f"({', '.join(earlier[:3])}{', ...' if len(earlier) > 3 else ''}); pass --overwrite "
                f"(overwrite=True) to replace them, or another --log-dir")


# --------------------------------------------------------------------------- data


def sample_frame_indices(num_frames: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` sorted frame indices, one uniformly inside each of ``count`` equal segments.

    Covers the whole video in order at any length; shorter videos repeat frames.
    """
    edges = np.linspace(0.0, num_frames, count + 1)
    picks = edges[:-1] + rng.random(count) * (edges[1:] - edges[:-1])
    return np.minimum(picks.astype(np.int64), num_frames - 1)


def split_videos(videos: list[BoxVideo], fraction: float, rng: np.random.Generator, min_train: int):
    """(train, heldout): a seeded random ``fraction`` held out, at least 2 if any, leaving ``min_train``."""
    limit = len(videos) - min_train  # the training side keeps its batch
    count = int(round(fraction * len(videos)))
    if fraction > 0:
        count = min(max(count, 2), limit)
    # One episode's boxes from two sources (a generated set's boxes/ and truth/) go to
    # the same side, never one each: whole episodes are held out, in a seeded random
    # order, until ``count`` videos are (one episode more at most, within the limit).
    keys = [episode_key(v) for v in videos]
    sizes = Counter(keys)
    heldout_episodes: set[str] = set()
    held = 0
    for i in rng.permutation(len(videos)):
        if held >= count:
            break
        if keys[i] not in heldout_episodes and held + sizes[keys[i]] <= limit:
            heldout_episodes.add(keys[i])
            held += sizes[keys[i]]
    if held < 2:  # too few to score held-out pairs
        heldout_episodes = set()
    heldout = [v for v, k in zip(videos, keys) if k in heldout_episodes]
    train_videos = [v for v, k in zip(videos, keys) if k not in heldout_episodes]
    return train_videos, heldout


BOX_SOURCE_FOLDERS = ("boxes", "truth")


def episode_key(video: BoxVideo) -> str:
    """The video's name without its box-source folder: ``push/boxes/push_0001`` and
    ``push/truth/push_0001`` are one episode, ``gripper/0`` and ``longstick/0`` two."""
    return "/".join(p for p in PurePosixPath(video.name).parts if p not in BOX_SOURCE_FOLDERS)


def recorded_episode(video: BoxVideo) -> tuple | None:
    """Which generated episode a video records (task, env, seed, attempt), or None when
    its ``extra`` does not say: the ``boxes/`` and ``truth/`` copies of one episode
    (detector and simulator boxes) differ in every box but not in this."""
    extra = video.extra
    if "seed" not in extra or "attempt" not in extra:
        return None
    return video.source.task, extra.get("env_id"), extra["seed"], extra["attempt"]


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
        digests = {video_digest(v) for v in train_videos}
        episodes = {recorded_episode(v) for v in train_videos} - {None}
        shared = [v.name for v in heldout if video_digest(v) in digests or recorded_episode(v) in episodes]
        if shared:
            raise DataError(f"{config.heldout_data}: {len(shared)} held-out videos are also in the training data "
                            f"{config.data} (e.g. {shared[:3]}); held-out scores would be inflated")
    else:
        train_videos, heldout = split_videos(demos, config.heldout_fraction, rng, config.videos_per_batch)
    check_alignable(heldout, config.eval_stride, "held-out data", "eval_stride=")  # now, not at the first score
    if len(train_videos) < config.videos_per_batch:
        raise DataError(
            f"{config.data}: {len(train_videos)} training videos, fewer than videos_per_batch="
            f"{config.videos_per_batch}"
        )
    return train_videos, heldout, skipped


# --------------------------------------------------------------------------- training


class _Logger:
    """CSV rows plus (optionally) TensorBoard scalars."""

    FIELDS = ("iteration", "loss", "seconds", "heldout_kendall_tau", "heldout_cycle_consistency")

    @staticmethod
    def files_in(log_dir: Path) -> list[Path]:
        """The files a run writes in ``log_dir`` that are there already."""
        if not log_dir.is_dir():
            return []
        csv_log = log_dir / "train_log.csv"
        return ([csv_log] if csv_log.exists() else []) + list(log_dir.glob("events.out.tfevents.*"))

    def __init__(self, log_dir: Path, tensorboard: bool):
        log_dir.mkdir(parents=True, exist_ok=True)
        # An earlier run's TensorBoard events beside this run's show as one tangled curve;
        # the config was validated, so replacing them was asked for.
        for earlier in self.files_in(log_dir):
            earlier.unlink()
        self._file = open(log_dir / "train_log.csv", "w", newline="")
        self._csv = csv.DictWriter(self._file, fieldnames=self.FIELDS)
        self._csv.writeheader()
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(log_dir=str(log_dir))

    def log(self, row: dict) -> None:
        self._csv.writerow({k: row.get(k, "") for k in self.FIELDS})
        if self._tb is not None:
            for key in ("loss", "heldout_kendall_tau", "heldout_cycle_consistency"):
                if row.get(key) is not None:
                    self._tb.add_scalar(key.replace("heldout_", "heldout/"), row[key], row["iteration"])

    def close(self) -> None:
        self._file.close()
        if self._tb is not None:
            self._tb.close()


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


def _portable_config(config: TrainConfig) -> dict:
    """The config for checkpoint metadata, with local paths reduced to their last component."""
    values = dataclasses.asdict(config)
    values["data"] = Path(config.data).name
    values["heldout_data"] = Path(config.heldout_data).name if config.heldout_data else None
    for local in ("output", "log_dir", "progress", "threads", "overwrite", "max_video_frames", "max_dataset_frames"):
        values.pop(local)
    return values


def train(config: TrainConfig) -> Path:
    """Train a reward as ``config`` says; return the path of the written checkpoint.
    Another run on the same output or log folder meanwhile is refused at its start."""
    config.validate()
    with hold_run_outputs(config), torch_threads(config.threads):
        config.validate()  # again under the locks: a run that held them may have written the output since
        return _train(config)


@contextlib.contextmanager
def hold_run_outputs(config: TrainConfig):
    """Lock the checkpoint path and the log folder for this run (:mod:`reward_models.run_lock`):
    hidden ``.<name>.lock`` files beside each."""
    output = Path(config.output)
    with contextlib.ExitStack() as stack:
        stack.enter_context(hold_output(output.with_name(f".{output.name}.lock"), f"output {output}",
                                        "wait for it to finish, or give this run another --output"))
        log = config.log_path.resolve()  # "." has no name
        lock = log.with_name(f".{log.name}.lock") if log.name else log / ".train_reward.lock"
        stack.enter_context(hold_output(lock, f"log folder {config.log_path}",
                                        "wait for it to finish, or give this run another --log-dir"))
        yield


def _train(config: TrainConfig) -> Path:
    from tqdm.auto import tqdm

    rng = np.random.default_rng(config.seed)
    train_videos, heldout, skipped = _load(config, rng)
    trainer = Trainer(config, train_videos, rng)
    output, log_dir = Path(config.output), config.log_path
    logger = _Logger(log_dir, config.tensorboard)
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
            "config": _portable_config(config),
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
