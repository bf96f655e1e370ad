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

Loading needs no torch. It checks the path (a regular file: never a directory, device
or FIFO, which it does not open), reads the safetensors header (8-byte length, at most
:data:`MAX_HEADER_BYTES` of JSON) and checks the format version, the metadata checksum,
and every tensor's name, dtype, shape and byte range against the architecture the
metadata describes (:func:`reward_models.inference.weight_shapes`), all before it
reads any tensor; then the tensor checksum (safetensors itself does not detect flipped
bytes, and a changed scale or node name in the metadata would change every reward
silently), finite weights, and the feature spec against this package's. Any problem
raises :class:`CheckpointError` naming the file. A model is never returned with
weights that were not all read from the file.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from reward_models.atomic import atomic_write
from reward_models.box_video import positive_finite
from reward_models.features import FEATURE_NAME, FEATURE_VERSION, feature_spec
from reward_models.inference import MODEL_NAMES, NumpyEncoder, as_numpy, weight_shapes

FORMAT_NAME = "graphirl-reward"
FORMAT_VERSION = 2  # 2: metadata_sha256
METADATA_KEY = "graphirl"
DISTANCES = ("l2", "squared")
GOAL_KEY = "goal_embedding"
ENCODER_PREFIX = "encoder."
# The shipped rewards' headers are 7 to 150 KB (their provenance lists the training
# videos); a header claiming more than this is not a checkpoint of this package.
MAX_HEADER_BYTES = 16 * 2**20
# The paper's model has about 10^5 weights; a metadata whose architecture needs more
# than this (the metadata checksum is no secret, so sizes can be inflated) is refused.
MAX_WEIGHT_BYTES = 256 * 2**20
# safetensors' dtype codes, named as numpy names them.
DTYPE_NAMES = {"F64": "float64", "F32": "float32", "F16": "float16", "BF16": "bfloat16", "I64": "int64",
               "I32": "int32", "I16": "int16", "I8": "int8", "U8": "uint8", "BOOL": "bool"}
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
    """Everything a learned reward needs: encoder, goal, scales, node order, provenance.

    ``encoder`` is a :class:`~reward_models.inference.NumpyEncoder` when loaded, or a
    torch encoder of :mod:`reward_models.models` from training; ``goal_embedding`` is a
    numpy array or torch tensor ``(embedding_size,)`` to match.
    """

    encoder: Any
    goal_embedding: Any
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

    versions = {}
    for key, distribution in (("graphirl_envs", "graphirl-envs"), ("torch", "torch")):
        try:
            versions[key] = metadata.version(distribution)
        except metadata.PackageNotFoundError:
            versions[key] = "unknown"
    return {**versions, "numpy": np.__version__, "python": platform.python_version()}


def _dtype_name(tensor) -> str:
    """``float32``, ``bfloat16``, ...: a numpy array's or torch tensor's dtype."""
    return str(tensor.dtype).removeprefix("torch.")


def tensor_checksum(tensors: dict) -> str:
    """Checksum over every tensor's name, dtype, shape and bytes (numpy arrays or torch tensors)."""
    digest = hashlib.sha256()
    for name in sorted(tensors):
        tensor = tensors[name]
        # Written as torch names the dtype: files written before numpy loading keep their sums.
        label = f"torch.{_dtype_name(tensor)}"
        array = np.ascontiguousarray(as_numpy(tensor))
        digest.update(f"{name}|{label}|{tuple(array.shape)}|".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def metadata_checksum(meta: dict) -> str:
    """Checksum of the metadata, every key but ``metadata_sha256`` itself."""
    body = {k: v for k, v in meta.items() if k != "metadata_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def save_checkpoint(path: str | os.PathLike, checkpoint: RewardCheckpoint) -> Path:
    """Write ``checkpoint`` to ``path`` atomically (temporary file, then rename)."""
    from safetensors.numpy import save_file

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
    not_float32 = sorted(f"{k}: {v.dtype}" for k, v in state.items() if _dtype_name(v) != "float32")
    if not_float32:
        raise CheckpointError(f"{where}: checkpoints hold float32 weights; the encoder has {not_float32[:4]} "
                              "(call encoder.float() first)")
    tensors = {ENCODER_PREFIX + k: np.array(as_numpy(v), dtype=np.float32, order="C") for k, v in state.items()}
    tensors[GOAL_KEY] = np.array(as_numpy(checkpoint.goal_embedding), dtype=np.float32, order="C")
    meta = checkpoint.metadata()
    meta["tensor_sha256"] = tensor_checksum(tensors)
    meta["metadata_sha256"] = metadata_checksum(meta)
    text = json.dumps(meta, allow_nan=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: save_file(tensors, tmp, metadata={METADATA_KEY: text}))  # shared: mode 0o644
    return path


def read_metadata(path: str | os.PathLike) -> dict:
    """The JSON metadata of a checkpoint, without reading or checking its weights."""
    with _open_checkpoint(path) as (where, fh, size):
        meta, _, _ = _read_header(fh, size, where)
    return meta


def load_checkpoint(path: str | os.PathLike) -> RewardCheckpoint:
    """Read and fully verify a checkpoint (numpy weights); raise :class:`CheckpointError` on any problem."""
    with _open_checkpoint(path) as (where, fh, size):
        meta, entries, data_start = _read_header(fh, size, where)
        model, node_names = _check_model(meta, where)
        expected = {ENCODER_PREFIX + k: v for k, v in weight_shapes(**model).items()}
        expected[GOAL_KEY] = (model["embedding_size"],)
        _check_entries(entries, expected, model["name"], where)
        # Every entry is checked against the architecture: the file's data is exactly the
        # bytes those tensors take, so reading it allocates no more than the model needs.
        fh.seek(0)
        raw = fh.read(size)
    if len(raw) != size:
        raise CheckpointError(f"{where}: not a readable safetensors file, truncated or corrupted (the file changed "
                              f"while it was read)")
    from safetensors.numpy import load

    try:
        tensors = load(raw)
    except Exception as exc:  # safetensors raises its own error type
        raise CheckpointError(f"{where}: not a readable safetensors file, truncated or corrupted ({exc})") from exc
    del raw
    if {k: (DTYPE_NAMES.get(v["dtype"]), tuple(v["shape"])) for k, v in entries.items()} != {
            k: (_dtype_name(t), t.shape) for k, t in tensors.items()}:
        raise CheckpointError(f"{where}: not a readable safetensors file, its tensors differ from its header")
    if tensor_checksum(tensors) != meta["tensor_sha256"]:
        raise CheckpointError(f"{where}: weights do not match their checksum (the file is corrupted)")
    for key, tensor in tensors.items():
        if key != GOAL_KEY and not np.isfinite(tensor).all():
            raise CheckpointError(f"{where}: weight {key} contains NaN or infinity")
    encoder = NumpyEncoder(model, {k[len(ENCODER_PREFIX):]: v for k, v in tensors.items() if k != GOAL_KEY})
    goal = tensors[GOAL_KEY]
    reward = _require(meta, "reward", dict, where)
    scale = reward.get("scale")
    default_distance = reward.get("default_distance")
    _check_reward_fields(goal, scale, default_distance, where)
    provenance = {k: v for k, v in meta.items() if k in ("training", "data", "versions", "tensor_sha256", "metadata_sha256")}
    return RewardCheckpoint(
        encoder=encoder,
        goal_embedding=goal,
        scale={k: float(v) for k, v in scale.items()},
        node_names=node_names,
        default_distance=default_distance,
        provenance=provenance,
    )


class _open_checkpoint:
    """``with _open_checkpoint(path) as (where, file, size)``: a regular file opened for
    reading, or a CheckpointError that says what the path is instead. Nothing but a
    regular file is opened (a FIFO would block, /dev/zero never end), and it is opened
    without blocking and checked again, in case the path changed in between."""

    def __init__(self, path: str | os.PathLike):
        if isinstance(path, (str, bytes)) and not path:  # Path("") is the working directory
            raise CheckpointError("no checkpoint path given (an empty string)")
        self.path = Path(path)
        self.where = str(self.path)
        self.file = None

    def _not_a_file(self, mode: int) -> CheckpointError:
        kind = ("a directory" if stat.S_ISDIR(mode) else "a FIFO (named pipe)" if stat.S_ISFIFO(mode)
                else "a character device" if stat.S_ISCHR(mode) else "a block device" if stat.S_ISBLK(mode)
                else "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
        if self.path.is_symlink():
            kind += f" (a symbolic link to {os.path.realpath(self.path)})"
        hint = " (name the .safetensors file)" if stat.S_ISDIR(mode) else ""
        return CheckpointError(f"{self.where}: {kind}, not a checkpoint file: a checkpoint is a regular "
                               f".safetensors file{hint}")

    def __enter__(self):
        where = self.where
        try:
            mode = os.stat(self.path).st_mode
        except FileNotFoundError:
            if self.path.is_symlink():
                raise CheckpointError(f"{where}: a broken symbolic link (to {os.readlink(self.path)!r}), no "
                                      f"checkpoint file behind it") from None
            # A bare name may be a shipped reward, which the loader does not look up itself
            # (reward_models.shipped resolves names; graphirl_envs.pretrained re-exports it).
            hint = (f" (for the shipped reward {where!r}, pass graphirl_envs.pretrained.resolve({where!r}))"
                    if not self.path.suffix and len(self.path.parts) == 1 else "")
            raise CheckpointError(f"{where}: no such checkpoint file{hint}") from None
        except NotADirectoryError:
            raise CheckpointError(f"{where}: no such checkpoint file (a parent of it is a file)") from None
        except OSError as exc:  # permission denied on a parent, a name too long, a symlink loop, ...
            raise CheckpointError(f"{where}: cannot be read ({exc.strerror or exc})") from None
        if not stat.S_ISREG(mode):
            raise self._not_a_file(mode)
        try:
            fd = os.open(self.path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
        except OSError as exc:
            raise CheckpointError(f"{where}: cannot be read ({exc.strerror or exc})") from None
        self.file = os.fdopen(fd, "rb")
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            self.file.close()
            raise self._not_a_file(info.st_mode)
        return where, self.file, info.st_size

    def __exit__(self, *exc) -> None:
        self.file.close()


def _unreadable(where: str, why: str) -> CheckpointError:
    return CheckpointError(f"{where}: not a readable safetensors file, truncated or corrupted ({why})")


def _read_header(fh, size: int, where: str) -> tuple[dict, dict[str, dict], int]:
    """The checked metadata, the tensor entries ``{name: {dtype, shape, data_offsets}}``
    with their byte ranges checked against the file, and where the data starts."""
    if size < 8:
        raise _unreadable(where, f"{size} bytes, shorter than a safetensors header's 8-byte length")
    header_size = int.from_bytes(fh.read(8), "little")
    if header_size > MAX_HEADER_BYTES:
        raise _unreadable(where, f"its header claims {header_size:,} bytes, more than the {MAX_HEADER_BYTES:,} "
                                 f"a checkpoint's may have")
    if 8 + header_size > size:
        raise _unreadable(where, f"its header claims {header_size:,} bytes of a {size:,}-byte file")
    try:
        header = json.loads(fh.read(header_size))
    except (ValueError, RecursionError) as exc:  # not JSON, not UTF-8, nested past the stack
        raise _unreadable(where, f"its header is not JSON: {type(exc).__name__}") from None
    if not isinstance(header, dict):
        raise _unreadable(where, "its header is not a JSON object")
    extra = header.pop("__metadata__", None) or {}
    if not isinstance(extra, dict):
        raise _unreadable(where, "its __metadata__ is not a JSON object")
    data_size = size - 8 - header_size
    ranges = []
    for name, entry in header.items():
        ok = (isinstance(entry, dict) and isinstance(entry.get("dtype"), str) and isinstance(entry.get("shape"), list)
              and all(type(d) is int and d >= 0 for d in entry["shape"])
              and isinstance(entry.get("data_offsets"), list) and len(entry["data_offsets"]) == 2
              and all(type(o) is int for o in entry["data_offsets"]))
        if not ok:
            raise _unreadable(where, f"tensor {name!r} has no valid dtype, shape and data_offsets in the header")
        begin, end = entry["data_offsets"]
        if not 0 <= begin <= end <= data_size:
            raise _unreadable(where, f"tensor {name!r} claims bytes {begin:,} to {end:,} of {data_size:,} bytes "
                                     f"of data")
        ranges.append((begin, end))
    ranges.sort()
    if [b for b, _ in ranges] != [0] + [e for _, e in ranges[:-1]] or (ranges[-1][1] if ranges else 0) != data_size:
        raise _unreadable(where, "its tensors do not tile its data (gaps, overlaps or trailing bytes)")

    text = extra.get(METADATA_KEY)
    if not isinstance(text, str):
        raise CheckpointError(f"{where}: no {METADATA_KEY!r} metadata; not a graphirl reward checkpoint")
    try:
        meta = json.loads(text)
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
    return meta, header, 8 + header_size


def _check_model(meta: dict, where: str) -> tuple[dict, tuple[str, ...]]:
    """The architecture ``{name, num_nodes, hidden_size, embedding_size}`` and node names the metadata describes."""
    model = _require(meta, "model", dict, where)
    name = model.get("name")
    if not isinstance(name, str) or name not in MODEL_NAMES:
        raise CheckpointError(f"{where}: unknown model {name!r} (this package has {sorted(MODEL_NAMES)})")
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
    if not isinstance(meta.get("tensor_sha256"), str):
        raise CheckpointError(f"{where}: metadata has no tensor_sha256 checksum")
    return {"name": name, "num_nodes": len(node_names), **sizes}, node_names


def _check_entries(entries: dict[str, dict], expected: dict[str, tuple[int, ...]], model: str, where: str) -> None:
    """Every tensor of the header is one the architecture has, float32, of its shape and byte size."""
    wrong_dtype = sorted(f"{k}: {DTYPE_NAMES.get(e['dtype'], e['dtype'])}" for k, e in entries.items()
                         if e["dtype"] != "F32")
    if wrong_dtype:
        raise CheckpointError(f"{where}: tensors not float32 {wrong_dtype[:4]}")  # only float32 is written
    weight_bytes = 4 * sum(math.prod(shape) for shape in expected.values())
    if weight_bytes > MAX_WEIGHT_BYTES:
        raise CheckpointError(f"{where}: its metadata describes a {model!r} model of {weight_bytes:,} bytes of "
                              f"weights, more than the {MAX_WEIGHT_BYTES:,} this package loads")
    if GOAL_KEY not in entries:
        raise CheckpointError(f"{where}: no {GOAL_KEY!r} tensor")
    names = set(entries) - {GOAL_KEY}
    wanted = set(expected) - {GOAL_KEY}
    strip = len(ENCODER_PREFIX)
    missing = sorted(k[strip:] for k in wanted - names)
    unexpected = sorted(k[strip:] if k.startswith(ENCODER_PREFIX) else k for k in names - wanted)
    wrong_shape = [f"{k[strip:]}: file {tuple(entries[k]['shape'])} vs model {expected[k]}"
                   for k in sorted(names & wanted) if tuple(entries[k]["shape"]) != expected[k]]
    if missing or unexpected or wrong_shape:
        raise CheckpointError(
            f"{where}: weights do not match the {model!r} model described in its metadata: "
            + "; ".join(part for part in (f"missing {missing}" if missing else "",
                                          f"unexpected {unexpected}" if unexpected else "",
                                          f"wrong shapes {wrong_shape}" if wrong_shape else "") if part)
        )
    goal_shape = tuple(entries[GOAL_KEY]["shape"])
    if goal_shape != expected[GOAL_KEY]:
        raise CheckpointError(f"{where}: {GOAL_KEY} has shape {goal_shape}, expected {expected[GOAL_KEY]}")
    for key, entry in entries.items():
        begin, end = entry["data_offsets"]
        if end - begin != 4 * math.prod(expected[key]):
            raise CheckpointError(f"{where}: tensor {key} takes {end - begin:,} bytes in the file, but a float32 "
                                  f"tensor of shape {expected[key]} takes {4 * math.prod(expected[key]):,}")


def _require(meta: dict, key: str, kind: type, where: str):
    value = meta.get(key)
    if not isinstance(value, kind):
        raise CheckpointError(f"{where}: metadata key {key!r} missing or not a {kind.__name__}")
    return value


def _check_reward_fields(goal, scale, default_distance, where: str) -> None:
    if _dtype_name(goal) not in ("float32", "float64", "float16"):
        raise CheckpointError(f"{where}: goal embedding must hold floats, got {goal.dtype}")
    goal = np.asarray(as_numpy(goal), dtype=np.float64)
    if goal.ndim != 1:
        raise CheckpointError(f"{where}: goal embedding must be a vector, got shape {tuple(goal.shape)}")
    if not np.isfinite(goal).all():
        raise CheckpointError(f"{where}: goal embedding has {int((~np.isfinite(goal)).sum())} NaN or infinite "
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
