"""Image reward checkpoints: one ``.safetensors`` file, weights plus JSON metadata, no pickle.

The layout is the graph checkpoints' (:mod:`reward_models.checkpoint`), told apart by
``kind: "image"`` in the metadata: tensors ``encoder.<name>`` (float32) and
``goal_embedding`` ``(embedding_size,)``; metadata under the ``graphirl`` key::

    format, format_version, kind   "graphirl-reward", 2, "image"
    model                          {"name", "embedding_size", "image_size"}
    method                         "xirl" | "tcn" | "lifs"
    reward                         {"default_distance": "l2" | "squared", "scale": {"l2": c, "squared": c_sq}}
    tensor_sha256, metadata_sha256 checksums, as the graph checkpoints'
    training, data, versions       provenance

Loading checks both checksums and, from the safetensors header alone, every tensor's
name, dtype and shape against the architecture the metadata describes, before any
tensor is read; any problem raises :class:`~reward_models.checkpoint.CheckpointError`
naming the file. A graph checkpoint is refused with the name of the graph wrapper.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import torch

from reward_models.checkpoint import (DISTANCES, FORMAT_NAME, FORMAT_VERSION, MIN_REWARD_SCALE, METADATA_KEY,
                                      CheckpointError, metadata_checksum, tensor_checksum)
from reward_models.data import positive_finite
from reward_models.image.encoders import ENCODERS, ImageEncoder, saved_state
from reward_models.image.losses import METHODS
from reward_models.models import checked_device

KIND = "image"
GOAL_KEY = "goal_embedding"
ENCODER_PREFIX = "encoder."
GRAPH_WRAPPER_HINT = ("a graph reward checkpoint (boxes in, no images): use graphirl_envs.LearnedGraphReward "
                      "(reward_models.reward.LearnedReward) for it")


@dataclass
class ImageRewardCheckpoint:
    encoder: ImageEncoder
    goal_embedding: torch.Tensor
    scale: dict[str, float]
    method: str
    default_distance: str = "l2"
    provenance: dict = field(default_factory=dict)

    def metadata(self) -> dict:
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "kind": KIND,
            "model": self.encoder.config(),
            "method": self.method,
            "reward": {"default_distance": self.default_distance, "scale": dict(self.scale)},
            **self.provenance,
        }


def _check_reward(goal: torch.Tensor, scale, distance, embedding_size: int, where: str) -> None:
    if tuple(goal.shape) != (embedding_size,):
        raise CheckpointError(f"{where}: {GOAL_KEY} has shape {tuple(goal.shape)}, expected ({embedding_size},)")
    if not torch.isfinite(goal).all():
        raise CheckpointError(f"{where}: {GOAL_KEY} contains NaN or infinity")
    if not isinstance(scale, dict) or set(scale) != set(DISTANCES):
        raise CheckpointError(f"{where}: reward scale must give a value for each of {DISTANCES}, got {scale!r}")
    for key, value in scale.items():
        if not positive_finite(value) or value < MIN_REWARD_SCALE:
            raise CheckpointError(f"{where}: reward scale {key!r} must be a finite number >= {MIN_REWARD_SCALE:g} "
                                  f"(below it the first frames embed at the goal), got {repr(value)[:40]}")
    if distance not in DISTANCES:
        raise CheckpointError(f"{where}: default distance {distance!r} is not one of {DISTANCES}")


def save_image_checkpoint(path: str | os.PathLike, checkpoint: ImageRewardCheckpoint) -> Path:
    """Write ``checkpoint`` to ``path`` atomically (temporary file, then rename)."""
    from safetensors.torch import save_file

    path = Path(path)
    where = str(path)
    encoder = checkpoint.encoder
    if checkpoint.method not in METHODS:
        raise CheckpointError(f"{where}: method {checkpoint.method!r} is not one of {METHODS}")
    _check_reward(checkpoint.goal_embedding, checkpoint.scale, checkpoint.default_distance, encoder.embedding_size,
                  where)
    state = saved_state(encoder)
    not_float32 = sorted(f"{k}: {v.dtype}" for k, v in state.items() if v.dtype != torch.float32)
    if not_float32:
        raise CheckpointError(f"{where}: checkpoints hold float32 weights; the encoder has {not_float32[:4]}")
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
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def is_image_checkpoint(path: str | os.PathLike) -> bool:
    """Whether a readable checkpoint file says it is an image reward (header only)."""
    try:
        return read_image_metadata(path, check_kind=False).get("kind") == KIND
    except CheckpointError:
        return False


def read_image_metadata(path: str | os.PathLike, check_kind: bool = True) -> dict:
    """The checked metadata of an image checkpoint (header only, no tensor is read)."""
    from safetensors import safe_open

    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise CheckpointError(f"{where}: no such checkpoint file" + (" (a directory)" if path.is_dir() else ""))
    try:
        with safe_open(where, framework="pt", device="cpu") as fh:
            header = fh.metadata() or {}
    except Exception as exc:
        raise CheckpointError(f"{where}: not a readable safetensors file, truncated or corrupted ({exc})") from exc
    if METADATA_KEY not in header:
        raise CheckpointError(f"{where}: no {METADATA_KEY!r} metadata; not a graphirl reward checkpoint")
    try:
        meta = json.loads(header[METADATA_KEY])
    except (ValueError, RecursionError) as exc:
        raise CheckpointError(f"{where}: metadata is not valid JSON ({exc})") from exc
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME or meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{where}: not a {FORMAT_NAME!r} version {FORMAT_VERSION} checkpoint")
    if check_kind and meta.get("kind") != KIND:
        raise CheckpointError(f"{where}: {GRAPH_WRAPPER_HINT}" if meta.get("kind", "graph") == "graph"
                              else f"{where}: a {meta.get('kind')!r} checkpoint, not an image reward")
    try:
        checksum = metadata_checksum(meta)
    except (ValueError, RecursionError) as exc:
        raise CheckpointError(f"{where}: metadata holds values JSON cannot represent ({exc})") from exc
    if meta.get("metadata_sha256") != checksum:
        raise CheckpointError(f"{where}: metadata does not match its checksum (the file is corrupted or was edited)")
    return meta


def load_image_checkpoint(path: str | os.PathLike, device: str | torch.device = "cpu") -> ImageRewardCheckpoint:
    """Read and fully verify an image reward checkpoint."""
    from safetensors import safe_open

    device = checked_device(device)
    if isinstance(path, str) and not path:
        raise CheckpointError("no checkpoint path given (an empty string)")
    path = Path(path)
    where = str(path)
    meta = read_image_metadata(path)
    model = meta.get("model")
    if not isinstance(model, dict) or model.get("name") not in ENCODERS:
        raise CheckpointError(f"{where}: unknown image model {model!r} (this package has {list(ENCODERS)})")
    if meta.get("method") not in METHODS:
        raise CheckpointError(f"{where}: unknown method {meta.get('method')!r} (one of {METHODS})")
    sizes = {k: model.get(k) for k in ("embedding_size", "image_size")}
    try:
        with torch.device("meta"):  # shapes only: nothing allocated for a model the metadata may inflate
            expected = saved_state(ImageEncoder(model["name"], **sizes))
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{where}: cannot build the model {model}: {exc}") from exc
    expected_keys = {ENCODER_PREFIX + k: tuple(v.shape) for k, v in expected.items()}
    expected_keys[GOAL_KEY] = (sizes["embedding_size"],)
    try:
        with safe_open(where, framework="pt", device="cpu") as fh:
            header = {k: (tuple(fh.get_slice(k).get_shape()), fh.get_slice(k).get_dtype()) for k in fh.keys()}
            missing = sorted(set(expected_keys) - set(header))
            unexpected = sorted(set(header) - set(expected_keys))
            wrong = [f"{k}: file {header[k][0]} vs model {expected_keys[k]}" for k in sorted(set(header) & set(expected_keys))
                     if header[k][0] != expected_keys[k]]
            dtypes = sorted(f"{k}: {d}" for k, (_, d) in header.items() if d != "F32")
            if missing or unexpected or wrong or dtypes:
                parts = [f"missing {missing[:5]}" if missing else "", f"unexpected {unexpected[:5]}" if unexpected
                         else "", f"wrong shapes {wrong[:5]}" if wrong else "", f"not float32 {dtypes[:4]}" if dtypes
                         else ""]
                raise CheckpointError(f"{where}: tensors do not match the {model['name']!r} model its metadata "
                                      f"describes ({model}): " + "; ".join(p for p in parts if p))
            tensors = {k: fh.get_tensor(k) for k in header}
    except CheckpointError:
        raise
    except Exception as exc:
        raise CheckpointError(f"{where}: not a readable safetensors file, truncated or corrupted ({exc})") from exc
    if meta.get("tensor_sha256") != tensor_checksum(tensors):
        raise CheckpointError(f"{where}: weights do not match their checksum (the file is corrupted)")
    bad = [k for k, t in tensors.items() if not torch.isfinite(t).all()]
    if bad:
        raise CheckpointError(f"{where}: tensors {bad[:4]} contain NaN or infinity")
    reward = meta.get("reward") if isinstance(meta.get("reward"), dict) else {}
    goal = tensors[GOAL_KEY]
    _check_reward(goal, reward.get("scale"), reward.get("default_distance"), sizes["embedding_size"], where)
    encoder = ImageEncoder(model["name"], **sizes)
    stored = {k[len(ENCODER_PREFIX):]: v for k, v in tensors.items() if k.startswith(ENCODER_PREFIX)}
    result = encoder.load_state_dict(stored, strict=False)
    left = [k for k in result.missing_keys if not k.endswith("num_batches_tracked")]
    if left or result.unexpected_keys:  # checked above; a model whose weights were not all read is never returned
        raise CheckpointError(f"{where}: weights missing {left} or unexpected {result.unexpected_keys}")
    encoder.to(device).eval()
    provenance = {k: v for k, v in meta.items() if k in ("training", "data", "versions", "tensor_sha256",
                                                           "metadata_sha256")}
    return ImageRewardCheckpoint(encoder=encoder, goal_embedding=goal.to(device),
                                 scale={k: float(v) for k, v in reward["scale"].items()}, method=meta["method"],
                                 default_distance=reward["default_distance"], provenance=provenance)
