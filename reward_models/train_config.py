"""The reward-training options (:class:`TrainConfig`) and their checks, made before
any data is read or any training starts; the run's hold on its outputs."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path

from reward_models.augment import AugmentConfig
from reward_models.checkpoint import DISTANCES
from reward_models.cli_args import arg, unwritable
from reward_models.data import MAX_DATASET_FRAMES, MAX_VIDEO_FRAMES
from reward_models.models import ENCODERS
from reward_models.run_lock import hold_output
from reward_models.tcc import LOSSES
from reward_models.train_log import TrainLog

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
    torch_threads: int = arg(1, "torch CPU threads while training, 0: torch's choice (the tensors are small: a 2nd thread helps only on an idle machine)")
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
            (0 <= self.torch_threads <= MAX_THREADS,
             f"torch_threads must be from 0 (torch's choice) to {MAX_THREADS} (this machine's cores), got {self.torch_threads}"),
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
        earlier = sorted(p.name for p in TrainLog.files_in(self.log_path))
        if earlier and not self.overwrite:
            # A run that failed leaves its logs too; with no checkpoint there, --overwrite replaces only them.
            raise ValueError(
                f"invalid training config: log folder {self.log_path} holds {len(earlier)} files of an earlier run "
                f"({', '.join(earlier[:3])}{', ...' if len(earlier) > 3 else ''}); pass --overwrite "
                f"(overwrite=True) to replace them, or another --log-dir")


def portable_config(config: TrainConfig) -> dict:
    """The config for checkpoint metadata, with local paths reduced to their last component."""
    values = dataclasses.asdict(config)
    values["data"] = Path(config.data).name
    values["heldout_data"] = Path(config.heldout_data).name if config.heldout_data else None
    for local in ("output", "log_dir", "progress", "torch_threads", "overwrite", "max_video_frames", "max_dataset_frames"):
        values.pop(local)
    return values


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
