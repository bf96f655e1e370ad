"""Reward checkpoints: one ``.safetensors`` file, weights plus JSON metadata, no pickle.

File layout
-----------
Tensors (float32): the encoder's state dict under ``encoder.<name>`` and the goal
embedding g as ``goal_embedding`` ``(embedding_size,)``. The safetensors header's
metadata holds one entry, ``graphirl``, a JSON object::

    format, format_version     "graphirl-reward", 2
    model                      {"name", "num_nodes", "hidden_size", "embedding_size"}
    node_names                 node order of the box axis
    features                   reward_models.features.feature_spec(node_names)
    reward                     {"default_distance": "l2" | "squared",
                                "scale": {"l2": c, "squared": c_sq}}
    tensor_sha256              checksum over every tensor's name, dtype, shape, bytes
    training, data, versions   provenance: the training config, the videos used
                               (ids, source counts, fingerprint), library versions
    metadata_sha256            checksum over all of the above (canonical JSON)

Loading checks the header, the format version, both checksums (safetensors itself
does not detect flipped bytes, and a changed scale or node name in the metadata
would change every reward silently), every weight name, shape and dtype against the
architecture (before any weight is allocated), and the feature spec against this
package's; any problem raises :class:`CheckpointError` naming the file. A model is
never returned with weights that were not all read from the file.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from reward_models.data import positive_finite
from reward_models.features import FEATURE_NAME, FEATURE_VERSION, feature_spec
from reward_models.models import ENCODERS, build_encoder

FORMAT_NAME = "graphirl-reward"
FORMAT_VERSION = 2  # 2: metadata_sha256
METADATA_KEY = "graphirl"
DISTANCES = ("l2", "squared")
GOAL_KEY = "goal_embedding"
ENCODER_PREFIX = "encoder."
# The reward is distance * (-1 / scale) in float32, which overflows to -inf from a scale
# of about 3e-39. Real scales are the mean first-frame distance to the goal, of order 1;
# one below this is an embedding collapsed onto its goal, whose rewards would be
# meaningless long before they overflow.
MIN_REWARD_SCALE = 1e-12
# And at the other end: first frames that far from the goal have squared distances near
# float32's limit (3.4e38), so a larger scale is an edited or broken file, whose rewards
# of ordinary embeddings would all round to -0.
MAX_REWARD_SCALE = {"l2": 1e18, "squared": 1e36}


class CheckpointError(ValueError):
    """A checkpoint file is missing, truncated, corrupted or does not match its metadata."""


@dataclass
class RewardCheckpoint:
    """Everything a learned reward needs: encoder, goal, scales, node order, provenance."""

    encoder: nn.Module
    goal_embedding: torch.Tensor
    scale: dict[str, float]
    node_names: tuple[str, ...]
    default_distance: str = "l2"
    provenance: dict = field(default_factory=dict)

    def metadata(self) -> dict:
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "model": self.encoder.config(),
            "node_names": list(self.node_names),
            "features": feature_spec(self.node_names),
            "reward": {"default_distance": self.default_distance, "scale": dict(self.scale)},
            **self.provenance,
        }


def library_versions() -> dict:
    from importlib import metadata

    try:
        package = metadata.version("graphirl-envs")
    except metadata.PackageNotFoundError:
        package = "unknown"
    return {"graphirl_envs": package, "torch": torch.__version__, "numpy": np.__version__, "python": platform.python_version()}


def tensor_checksum(tensors: dict[str, torch.Tensor]) -> str:
    digest = hashlib.sha256()
    for name in sorted(tensors):
        tensor = tensors[name].detach().cpu().contiguous()
        digest.update(f"{name}|{tensor.dtype}|{tuple(tensor.shape)}|".encode())
        digest.update(tensor.numpy().tobytes())
    return digest.hexdigest()


def metadata_checksum(meta: dict) -> str:
    """Checksum of the metadata, every key but ``metadata_sha256`` itself."""
    body = {k: v for k, v in meta.items() if k != "metadata_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def save_checkpoint(path: str | os.PathLike, checkpoint: RewardCheckpoint) -> Path:
    """Write ``checkpoint`` to ``path`` atomically (temporary file, then rename)."""
    from safetensors.torch import save_file

    path = Path(path)
    where = str(path)
    _check_reward_fields(checkpoint.goal_embedding, checkpoint.scale, checkpoint.default_distance, where)
    # Refused here what load_checkpoint would refuse: nothing is saved that cannot be read.
    encoder, node_names = checkpoint.encoder, checkpoint.node_names
    if getattr(encoder, "num_nodes", None) != len(node_names):
        raise CheckpointError(f"{where}: the encoder has {getattr(encoder, 'num_nodes', None)} nodes but "
                              f"{len(node_names)} node_names {list(node_names)}")
    if tuple(checkpoint.goal_embedding.shape) != (encoder.embedding_size,):
        raise CheckpointError(f"{where}: goal embedding of shape {tuple(checkpoint.goal_embedding.shape)} for an "
                              f"encoder of embedding size {encoder.embedding_size}")
    state = encoder.state_dict()
    not_float32 = sorted(f"{k}: {v.dtype}" for k, v in state.items() if v.dtype != torch.float32)
    if not_float32:
        raise CheckpointError(f"{where}: checkpoints hold float32 weights; the encoder has {not_float32[:4]} "
                              "(call encoder.float() first)")
    tensors = {ENCODER_PREFIX + k: v.detach().cpu().contiguous().clone() for k, v in state.items()}
    tensors[GOAL_KEY] = checkpoint.goal_embedding.detach().cpu().float().contiguous().clone()
    meta = checkpoint.metadata()
    meta["tensor_sha256"] = tensor_checksum(tensors)
    meta["metadata_sha256"] = metadata_checksum(meta)
    text = json.dumps(meta, allow_nan=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        save_file(tensors, tmp, metadata={METADATA_KEY: text})
        os.chmod(tmp, 0o644)  # mkstemp makes it private; a checkpoint is meant to be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_metadata(path: str | os.PathLike) -> dict:
    """The JSON metadata of a checkpoint, without reading or checking its weights."""
    meta, _ = _read(Path(path), with_tensors=False)
    return meta


def checked_device(device: str | torch.device) -> torch.device:
    """``device`` as a torch device whose backend this torch has available (``cuda:1`` on
    a one-GPU machine passes, and fails in torch), or a ValueError that names it."""
    try:
        device = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device {device!r} is not a torch device ('cpu', 'cuda', 'cuda:1', ...): {exc}") from None
    backend = getattr(torch, device.type, None)  # torch.cuda, torch.mps, ...
    if device.type != "cpu" and not (hasattr(backend, "is_available") and backend.is_available()):
        raise ValueError(f"device {str(device)!r}: this torch build has no usable {device.type} device; use 'cpu'")
    return device


def load_checkpoint(path: str | os.PathLike, device: str | torch.device = "cpu") -> RewardCheckpoint:
    """Read and fully verify a checkpoint; raise :class:`CheckpointError` on any problem."""
    device = checked_device(device)
    if isinstance(path, str) and not path:  # Path("") is the working directory
        raise CheckpointError("no checkpoint path given (an empty string)")
    path = Path(path)
    meta, tensors = _read(path, with_tensors=True)
    where = str(path)

    model = _require(meta, "model", dict, where)
    name = model.get("name")
    if not isinstance(name, str) or name not in ENCODERS:
        raise CheckpointError(f"{where}: unknown model {name!r} (this package has {sorted(ENCODERS)})")
    node_names = tuple(_require(meta, "node_names", list, where))
    if not all(isinstance(n, str) for n in node_names) or len(set(node_names)) != len(node_names):
        raise CheckpointError(f"{where}: node_names must be distinct strings, got {list(node_names)}")
    if model.get("num_nodes") != len(node_names):
        raise CheckpointError(f"{where}: model.num_nodes {model.get('num_nodes')!r} != {len(node_names)} node_names")
    features = _require(meta, "features", dict, where)
    if features.get("name") != FEATURE_NAME or features.get("version") != FEATURE_VERSION:
        raise CheckpointError(
            f"{where}: trained on features {features.get('name')!r} version {features.get('version')!r}, but this "
            f"package computes {FEATURE_NAME!r} version {FEATURE_VERSION!r}"
        )
    if features != feature_spec(node_names):
        raise CheckpointError(f"{where}: feature spec does not match its node names {list(node_names)}")
    sizes = {key: model.get(key) for key in ("hidden_size", "embedding_size")}
    for key, value in sizes.items():
        if type(value) is not int or value < 1:
            raise CheckpointError(f"{where}: model.{key} must be a positive integer, got {value!r}")

    def build(device):
        with torch.device(device):
            return build_encoder(name, num_nodes=len(node_names), **sizes)

    # The architecture on the meta device first: its shapes are checked against the
    # file's before any memory is allocated for a model the metadata may have inflated.
    try:
        expected = build("meta").state_dict()
    except (TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{where}: cannot build model from {model}: {exc}") from exc
    stored = {k[len(ENCODER_PREFIX):]: v for k, v in tensors.items() if k.startswith(ENCODER_PREFIX)}
    missing = sorted(set(expected) - set(stored))
    unexpected = sorted(set(stored) - set(expected))
    wrong_shape = [
        f"{k}: file {tuple(stored[k].shape)} vs model {tuple(expected[k].shape)}"
        for k in sorted(set(expected) & set(stored))
        if stored[k].shape != expected[k].shape
    ]
    extra_tensors = sorted(set(tensors) - {ENCODER_PREFIX + k for k in stored} - {GOAL_KEY})
    if missing or unexpected or wrong_shape or extra_tensors:
        raise CheckpointError(
            f"{where}: weights do not match the {name!r} model described in its metadata: "
            + "; ".join(
                part
                for part in (
                    f"missing {missing}" if missing else "",
                    f"unexpected {unexpected + extra_tensors}" if unexpected or extra_tensors else "",
                    f"wrong shapes {wrong_shape}" if wrong_shape else "",
                )
                if part
            )
        )
    for key, tensor in stored.items():
        if not torch.isfinite(tensor).all():
            raise CheckpointError(f"{where}: weight {ENCODER_PREFIX + key} contains NaN or infinity")
    encoder = build("cpu")
    encoder.load_state_dict(stored, strict=True)

    if GOAL_KEY not in tensors:
        raise CheckpointError(f"{where}: no {GOAL_KEY!r} tensor")
    goal = tensors[GOAL_KEY]
    if goal.shape != (encoder.embedding_size,):
        raise CheckpointError(f"{where}: {GOAL_KEY} has shape {tuple(goal.shape)}, expected ({encoder.embedding_size},)")
    reward = _require(meta, "reward", dict, where)
    scale = reward.get("scale")
    default_distance = reward.get("default_distance")
    _check_reward_fields(goal, scale, default_distance, where)

    provenance = {k: v for k, v in meta.items() if k in ("training", "data", "versions", "tensor_sha256", "metadata_sha256")}
    encoder.to(device).eval()
    return RewardCheckpoint(
        encoder=encoder,
        goal_embedding=goal.to(device),
        scale={k: float(v) for k, v in scale.items()},
        node_names=node_names,
        default_distance=default_distance,
        provenance=provenance,
    )


def _read(path: Path, with_tensors: bool) -> tuple[dict, dict[str, torch.Tensor]]:
    from safetensors import safe_open

    where = str(path)
    if path.is_dir():
        raise CheckpointError(f"{where}: a directory, not a checkpoint file (name the .safetensors file)")
    if path.exists() and not path.is_file():
        raise CheckpointError(f"{where}: not a regular file (a checkpoint is a .safetensors file)")
    if not path.is_file():
        # A bare name may be one of graphirl_envs' shipped rewards, which this package
        # (independent of graphirl_envs) does not look up itself.
        hint = (f" (for the shipped reward {where!r}, pass graphirl_envs.pretrained.resolve({where!r}))"
                if not path.suffix and len(path.parts) == 1 else "")
        raise CheckpointError(f"{where}: no such checkpoint file{hint}")
    tensors: dict[str, torch.Tensor] = {}
    try:
        with safe_open(where, framework="pt", device="cpu") as fh:
            header = fh.metadata() or {}
            if with_tensors:
                for key in fh.keys():
                    tensors[key] = fh.get_tensor(key)
    except Exception as exc:  # safetensors raises its own error type, OSError, ...
        raise CheckpointError(f"{where}: not a readable safetensors file, truncated or corrupted ({exc})") from exc
    if METADATA_KEY not in header:
        raise CheckpointError(f"{where}: no {METADATA_KEY!r} metadata; not a graphirl reward checkpoint")
    try:
        meta = json.loads(header[METADATA_KEY])
    except (ValueError, RecursionError) as exc:  # JSONDecodeError is a ValueError; nesting past the stack
        raise CheckpointError(f"{where}: metadata is not valid JSON ({type(exc).__name__}: {exc})") from exc
    if isinstance(meta, dict) and meta.get("kind", "graph") != "graph":  # reward_models.image writes kind "image"
        raise CheckpointError(f"{where}: an {meta.get('kind')!r} reward checkpoint, not a graph reward: use "
                              "graphirl_envs.LearnedImageReward (reward_models.image.reward.ImageReward) for it")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise CheckpointError(f"{where}: metadata format is not {FORMAT_NAME!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{where}: checkpoint format version {meta.get('format_version')!r}; this package reads {FORMAT_VERSION}"
        )
    try:
        checksum = metadata_checksum(meta)
    except (ValueError, RecursionError) as exc:  # NaN or infinity (json.loads takes them), deep nesting
        raise CheckpointError(f"{where}: metadata holds values JSON cannot represent ({exc})") from exc
    if meta.get("metadata_sha256") != checksum:
        raise CheckpointError(f"{where}: metadata does not match its checksum (the file is corrupted or was edited)")
    if with_tensors:
        # Before the checksum, which numpy cannot take of every torch dtype (bfloat16).
        wrong_dtype = sorted(f"{k}: {t.dtype}" for k, t in tensors.items() if t.dtype != torch.float32)
        if wrong_dtype:
            raise CheckpointError(f"{where}: tensors not float32 {wrong_dtype[:4]}")  # only float32 is written
        expected_sum = meta.get("tensor_sha256")
        if not isinstance(expected_sum, str):
            raise CheckpointError(f"{where}: metadata has no tensor_sha256 checksum")
        if tensor_checksum(tensors) != expected_sum:
            raise CheckpointError(f"{where}: weights do not match their checksum (the file is corrupted)")
    return meta, tensors


def _require(meta: dict, key: str, kind: type, where: str):
    value = meta.get(key)
    if not isinstance(value, kind):
        raise CheckpointError(f"{where}: metadata key {key!r} missing or not a {kind.__name__}")
    return value


def _check_reward_fields(goal: torch.Tensor, scale, default_distance, where: str) -> None:
    if goal.ndim != 1:
        raise CheckpointError(f"{where}: goal embedding must be a vector, got shape {tuple(goal.shape)}")
    if not torch.isfinite(goal).all():
        raise CheckpointError(f"{where}: goal embedding has {int((~torch.isfinite(goal)).sum())} NaN or infinite "
                              f"values")
    if not isinstance(scale, dict) or set(scale) != set(DISTANCES):
        raise CheckpointError(f"{where}: reward scale must give a value for each of {DISTANCES}, got {scale!r}")
    for key, value in scale.items():
        if not positive_finite(value):
            raise CheckpointError(f"{where}: reward scale {key!r} must be a positive finite number, "
                                  f"got {repr(value)[:40]}")
        if value < MIN_REWARD_SCALE:
            raise CheckpointError(f"{where}: reward scale {key!r} is {value:.3g}, below {MIN_REWARD_SCALE:g}: the "
                                  f"first frames embed at the goal (a collapsed embedding); rewards of -distance / "
                                  f"scale would be meaningless, and -inf in float32 below about 3e-39")
        if value > MAX_REWARD_SCALE[key]:
            raise CheckpointError(f"{where}: reward scale {key!r} is {value:.3g}, above {MAX_REWARD_SCALE[key]:g}: "
                                  f"first frames that far from the goal have squared distances beyond float32's "
                                  f"range (is the file edited?)")
    if default_distance not in DISTANCES:
        raise CheckpointError(f"{where}: default distance {default_distance!r} is not one of {DISTANCES}")
