"""Checkpoints (safetensors + JSON, no pickle) and the reward object."""

from __future__ import annotations

import copy
import json
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from reward_models.checkpoint import (
    CheckpointError,
    RewardCheckpoint,
    load_checkpoint,
    metadata_checksum,
    read_metadata,
    save_checkpoint,
    tensor_checksum,
)
from reward_models.data import load_dataset
from reward_models.features import graph_features
from reward_models.models import build_encoder
from reward_models.reward import LearnedReward
from reward_models.synthetic import NODE_NAMES, push_videos


def small_checkpoint(model="interaction", seed=0) -> RewardCheckpoint:
    torch.manual_seed(seed)
    encoder = build_encoder(model, num_nodes=3, hidden_size=16, embedding_size=8)
    return RewardCheckpoint(
        encoder=encoder,
        goal_embedding=torch.randn(8),
        scale={"l2": 2.0, "squared": 5.0},
        node_names=NODE_NAMES,
        default_distance="l2",
        provenance={"training": {"note": "unit test"}},
    )


def frames(count=7, seed=0):
    video = push_videos(1, seed=seed, num_frames=count)[0]
    return video.boxes, video.mask


def rewrite(path, tensors=None, metadata=None, sign_tensors=True, sign_metadata=True):
    """Rewrite a checkpoint with edited tensors / metadata, optionally re-signing each part."""
    tensors = dict(load_file(path)) if tensors is None else tensors
    meta = read_metadata(path) if metadata is None else metadata
    if sign_tensors:
        meta["tensor_sha256"] = tensor_checksum(tensors)
    if sign_metadata:
        meta["metadata_sha256"] = metadata_checksum(meta)
    save_file(tensors, str(path), metadata={"graphirl": json.dumps(meta)})


# --------------------------------------------------------------------------- round trip


@pytest.mark.parametrize("model", ["interaction", "mlp"])
def test_save_load_gives_identical_predictions(tmp_path, model):
    checkpoint = small_checkpoint(model)
    path = save_checkpoint(tmp_path / "r.safetensors", checkpoint)
    boxes, mask = frames()
    before = LearnedReward(checkpoint).predict(boxes, mask)
    after = LearnedReward.load(path).predict(boxes, mask)
    np.testing.assert_array_equal(before, after)
    loaded = load_checkpoint(path)  # numpy weights, bit for bit the module's
    for key, value in checkpoint.encoder.state_dict().items():
        np.testing.assert_array_equal(loaded.encoder.state_dict()[key], value.numpy())
        assert loaded.encoder.state_dict()[key].dtype == np.float32
    np.testing.assert_array_equal(loaded.goal_embedding, checkpoint.goal_embedding.numpy())
    assert loaded.scale == {"l2": 2.0, "squared": 5.0}
    assert loaded.encoder.config() == checkpoint.encoder.config()


def test_file_is_safetensors_with_json_metadata(tmp_path):
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    raw = path.read_bytes()
    header_size = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8 : 8 + header_size])
    meta = json.loads(header["__metadata__"]["graphirl"])
    assert meta["format"] == "graphirl-reward" and meta["format_version"] == 2
    assert meta["model"] == {"name": "interaction", "num_nodes": 3, "hidden_size": 16, "embedding_size": 8}
    assert meta["node_names"] == list(NODE_NAMES)
    assert meta["features"]["per_node"][4:] == [f"centroid_distance_to:{n}" for n in NODE_NAMES]
    assert meta["reward"] == {"default_distance": "l2", "scale": {"l2": 2.0, "squared": 5.0}}
    assert "goal_embedding" in header and any(k.startswith("encoder.phi_self") for k in header)
    assert b"pickle" not in raw and raw[8:9] == b"{"


# --------------------------------------------------------------------------- refusals


def test_missing_truncated_and_garbage_files_are_refused(tmp_path):
    with pytest.raises(CheckpointError, match=r"absent\.safetensors: no such checkpoint file"):
        load_checkpoint(tmp_path / "absent.safetensors")
    with pytest.raises(CheckpointError, match=r": a directory, not a checkpoint file"):
        load_checkpoint(tmp_path)
    with pytest.raises(CheckpointError, match=r"null: a character device, not a checkpoint file"):
        load_checkpoint("/dev/null")
    with pytest.raises(CheckpointError, match=r"no checkpoint path given \(an empty string\)"):
        load_checkpoint("")
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    raw = path.read_bytes()
    for cut in (4, 100, len(raw) - 10):
        (tmp_path / "cut.safetensors").write_bytes(raw[:cut])
        with pytest.raises(CheckpointError, match=r"cut\.safetensors: not a readable safetensors file"):
            LearnedReward.load(tmp_path / "cut.safetensors")
    (tmp_path / "torch.pt").write_bytes(b"\x80\x04\x95" + b"\x00" * 64)  # a pickle stream
    with pytest.raises(CheckpointError, match=r"torch\.pt: not a readable safetensors file"):
        load_checkpoint(tmp_path / "torch.pt")


def test_a_device_this_torch_cannot_use_is_named(tmp_path):
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    with pytest.raises(ValueError, match="device 'gpu' is not a torch device"):
        LearnedReward.load(path, device="gpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="device 'cuda:1': this torch build has no usable cuda device"):
            LearnedReward.load(path, device="cuda:1")
    assert LearnedReward.load(path, device=torch.device("cpu")).predict(frames(count=1)[0]).shape == (1,)


def test_flipped_weight_bytes_fail_the_checksum(tmp_path):
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    raw = bytearray(path.read_bytes())
    raw[-3] ^= 0xFF  # inside the last tensor's data; the header stays valid
    path.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match=r"r\.safetensors: weights do not match their checksum"):
        LearnedReward.load(path)


def test_plain_safetensors_without_our_metadata_is_refused(tmp_path):
    save_file({"w": torch.zeros(3)}, str(tmp_path / "other.safetensors"))
    with pytest.raises(CheckpointError, match="not a graphirl reward checkpoint"):
        load_checkpoint(tmp_path / "other.safetensors")


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda m: m["model"].update(hidden_size=32), r"wrong shapes \['phi_aggregate\.0\.bias: file \(16,\) vs model \(32,\)"),
        (lambda m: m["model"].update(name="transformer"), "unknown model 'transformer'"),
        (lambda m: m.update(node_names=["a", "b"]), r"model\.num_nodes 3 != 2 node_names"),
        (lambda m: m["features"].update(version=2), "trained on features .* version 2, but this package computes"),
        (lambda m: m["features"].update(version="1"), r"version '1', but this package computes .* version 1$"),
        (lambda m: m["model"].update(num_nodes="3"), r"model\.num_nodes '3' != 3 node_names"),
        (lambda m: m["reward"]["scale"].update(l2="1.0"), r"scale 'l2' must be a positive finite number, got '1.0'"),
        (lambda m: m["reward"]["scale"].update(l2=1e300), r"reward scale 'l2' is 1e\+300, above 1e\+18"),
        (lambda m: m["reward"]["scale"].update(squared=1e37), r"reward scale 'squared' is 1e\+37, above 1e\+36"),
        (lambda m: m["reward"].update(default_distance="cosine"), "default distance 'cosine'"),
        (lambda m: m["reward"]["scale"].update(l2=0.0), "reward scale 'l2' must be a positive finite number"),
        (lambda m: m["reward"]["scale"].pop("squared"), "reward scale must give a value for each of"),
        (lambda m: m["reward"]["scale"].update(l2=True), "reward scale 'l2' must be a positive finite number"),
        (lambda m: m["reward"]["scale"].update(squared=1e-300), r"reward scale 'squared' is 1e-300, below 1e-12"),
        (lambda m: m.update(format_version=9), "checkpoint format version 9"),
        (lambda m: m["features"]["per_node"].reverse(), "feature spec does not match its node names"),
        (lambda m: m.update(node_names=m["node_names"][::-1]), "feature spec does not match its node names"),
        (lambda m: m.pop("tensor_sha256"), "no tensor_sha256 checksum"),
        (lambda m: m.update(node_names=["gripper", "gripper", "goal"]), "node_names must be distinct strings"),
        (lambda m: m["model"].update(hidden_size=-1), r"model\.hidden_size must be a positive integer, got -1"),
        (lambda m: m["model"].update(embedding_size="8"), r"model\.embedding_size must be a positive integer, got '8'"),
    ],
)
def test_metadata_that_does_not_match_the_weights_is_refused(tmp_path, edit, message):
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    meta = read_metadata(path)
    edit(meta)
    rewrite(path, metadata=meta, sign_tensors=False)
    with pytest.raises(CheckpointError, match=message) as info:
        LearnedReward.load(path)
    assert "r.safetensors" in str(info.value)


def test_edited_metadata_fails_its_checksum(tmp_path):
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    raw = path.read_bytes()
    edited = raw.replace(b'\\"l2\\": 2.0', b'\\"l2\\": 9.0', 1)  # the scale, inside the JSON header
    assert edited != raw and len(edited) == len(raw)
    path.write_bytes(edited)
    with pytest.raises(CheckpointError, match=r"r\.safetensors: metadata does not match its checksum"):
        read_metadata(path)
    with pytest.raises(CheckpointError, match="metadata does not match its checksum"):
        LearnedReward.load(path)


def test_inflated_sizes_are_refused_before_any_weight_is_allocated(tmp_path, monkeypatch):
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    meta = read_metadata(path)
    meta["model"]["hidden_size"] = 10**6  # a real (1e6, 1e6) layer would need terabytes
    rewrite(path, metadata=meta, sign_tensors=False)
    with pytest.raises(CheckpointError, match=r"wrong shapes .*file \(16,\) vs model \(1000000,\)"):
        load_checkpoint(path)


def test_weights_of_another_dtype_are_refused(tmp_path):
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    tensors = dict(load_file(path))
    rewrite(path, tensors={**tensors, "goal_embedding": tensors["goal_embedding"].long()})
    with pytest.raises(CheckpointError, match=r"not float32 \['goal_embedding: int64'\]"):
        load_checkpoint(path)
    rewrite(path, tensors={**tensors, "encoder.phi_self.0.bias": tensors["encoder.phi_self.0.bias"].half()})
    with pytest.raises(CheckpointError, match=r"not float32 \['encoder.phi_self.0.bias: float16'\]"):
        load_checkpoint(path)


def test_hostile_files_fail_with_a_checkpoint_error(tmp_path):
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    tensors = dict(load_file(path))
    bf16 = {**tensors, "goal_embedding": tensors["goal_embedding"].bfloat16()}
    rewrite(path, tensors=bf16, sign_tensors=False)  # numpy has no bfloat16: no checksum can be taken
    with pytest.raises(CheckpointError, match=r"not float32 \['goal_embedding: bfloat16'\]"):
        load_checkpoint(path)
    edits = {
        "an unhashable model name": lambda m: m["model"].update(name=["mlp"]),
        "a scale beyond float": lambda m: m["reward"]["scale"].update(l2=10**400),
        "NaN in the metadata": lambda m: m["training"].update(loss=float("nan")),
    }
    messages = {"an unhashable model name": "unknown model", "a scale beyond float": "positive finite number",
                "NaN in the metadata": "JSON cannot represent"}
    for what, edit in edits.items():
        meta = read_metadata(save_checkpoint(path, small_checkpoint()))
        edit(meta)
        if what == "NaN in the metadata":
            save_file(dict(load_file(path)), str(path), metadata={"graphirl": json.dumps(meta)})
        else:
            rewrite(path, metadata=meta)
        with pytest.raises(CheckpointError, match=messages[what]):
            load_checkpoint(path)
    nested = read_metadata(save_checkpoint(path, small_checkpoint()))
    text = json.dumps(nested)[:-1] + ', "deep": ' + "[" * 100_000 + "]" * 100_000 + "}"
    save_file(dict(load_file(path)), str(path), metadata={"graphirl": text})
    with pytest.raises(CheckpointError, match="not valid JSON"):
        read_metadata(path)


def test_save_refuses_what_load_would_refuse(tmp_path):
    checkpoint = small_checkpoint()
    path = tmp_path / "r.safetensors"
    with pytest.raises(CheckpointError, match="the encoder has 3 nodes but 2 node_names"):
        save_checkpoint(path, replace(checkpoint, node_names=("gripper", "goal")))
    with pytest.raises(CheckpointError, match=r"goal embedding of shape \(5,\) for an encoder of embedding size 8"):
        save_checkpoint(path, replace(checkpoint, goal_embedding=torch.zeros(5)))
    with pytest.raises(CheckpointError, match="float32 weights; the encoder has .*torch.float64"):
        save_checkpoint(path, replace(checkpoint, encoder=copy.deepcopy(checkpoint.encoder).double()))
    assert not path.exists()


def test_missing_extra_and_nan_tensors_are_refused(tmp_path):
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    tensors = dict(load_file(path))
    rewrite(path, tensors={k: v for k, v in tensors.items() if k != "encoder.phi_self.0.bias"})
    with pytest.raises(CheckpointError, match=r"missing \['phi_self\.0\.bias'\]"):
        load_checkpoint(path)
    rewrite(path, tensors={**tensors, "encoder.extra.weight": torch.zeros(2)})
    with pytest.raises(CheckpointError, match=r"unexpected \['extra\.weight'\]"):
        load_checkpoint(path)
    poisoned = dict(tensors)
    poisoned["encoder.phi_self.0.weight"] = poisoned["encoder.phi_self.0.weight"].clone()
    poisoned["encoder.phi_self.0.weight"][0, 0] = float("nan")
    rewrite(path, tensors=poisoned)
    with pytest.raises(CheckpointError, match=r"encoder\.phi_self\.0\.weight contains NaN"):
        load_checkpoint(path)
    rewrite(path, tensors={**tensors, "goal_embedding": torch.zeros(5)})
    with pytest.raises(CheckpointError, match=r"goal_embedding has shape \(5,\), expected \(8,\)"):
        load_checkpoint(path)
    rewrite(path, tensors={k: v for k, v in tensors.items() if k != "goal_embedding"})
    with pytest.raises(CheckpointError, match="no 'goal_embedding' tensor"):
        load_checkpoint(path)


def test_saving_refuses_undefined_rewards(tmp_path):
    checkpoint = small_checkpoint()
    checkpoint.scale = {"l2": float("nan"), "squared": 1.0}
    with pytest.raises(CheckpointError, match="positive finite"):
        save_checkpoint(tmp_path / "r.safetensors", checkpoint)
    checkpoint.scale = {"l2": 1.0, "squared": 1e-39}  # its rewards would be -inf
    with pytest.raises(CheckpointError, match="a collapsed embedding.*-inf in float32"):
        save_checkpoint(tmp_path / "r.safetensors", checkpoint)
    checkpoint.scale = {"l2": 1.0, "squared": 1.0}
    checkpoint.goal_embedding = checkpoint.goal_embedding.clone()
    checkpoint.goal_embedding[2] = float("nan")
    with pytest.raises(CheckpointError, match="goal embedding has 1 NaN or infinite values"):
        save_checkpoint(tmp_path / "r.safetensors", checkpoint)
    assert not list(tmp_path.iterdir()), "nothing may be written for a refused checkpoint"


# --------------------------------------------------------------------------- the reward object


def test_reward_interface_and_determinism():
    reward = LearnedReward(small_checkpoint())
    assert reward.node_names == NODE_NAMES
    assert reward.feature_spec["name"] == "box_xyxy+centroid_distances"
    assert reward.distance == "l2" and reward.scale == 2.0
    boxes, mask = frames(count=9)
    r = reward.predict(boxes, mask)
    assert r.shape == (9,) and r.dtype == np.float32 and np.isfinite(r).all() and (r <= 0).all()
    np.testing.assert_array_equal(reward.predict(boxes, mask), r)
    singles = np.concatenate([reward.predict(boxes[i : i + 1], mask[i : i + 1]) for i in range(9)])
    np.testing.assert_allclose(singles, r, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(reward.predict(boxes, np.ones((9, 3), bool)), reward.predict(boxes))
    assert torch.is_grad_enabled(), "predict must not switch gradients off globally"


def test_reward_matches_the_definition_for_both_distances():
    checkpoint = small_checkpoint()
    boxes, mask = frames()
    with torch.no_grad():
        psi = checkpoint.encoder(torch.from_numpy(graph_features(boxes, mask)), torch.from_numpy(mask)).double()
    distance = (psi - checkpoint.goal_embedding.double()).norm(dim=1).numpy()
    l2 = LearnedReward(checkpoint, distance="l2").predict(boxes, mask)
    squared = LearnedReward(checkpoint, distance="squared").predict(boxes, mask)
    np.testing.assert_allclose(l2, -distance / 2.0, rtol=1e-5)
    np.testing.assert_allclose(squared, -(distance**2) / 5.0, rtol=1e-5)
    np.testing.assert_allclose(LearnedReward(checkpoint).rewards_from_embeddings(psi.numpy(), "squared"), squared, rtol=1e-5)
    with pytest.raises(ValueError, match="distance must be one of"):
        LearnedReward(checkpoint, distance="cosine")


def test_masked_node_boxes_do_not_change_the_reward():
    reward = LearnedReward(small_checkpoint())
    boxes, _ = frames(count=4)
    mask = np.ones((4, 3), bool)
    mask[:, 1] = False
    moved = boxes.copy()
    moved[:, 1] = [0.9, 0.9, 1.0, 1.0]
    np.testing.assert_array_equal(reward.predict(boxes, mask), reward.predict(moved, mask))
    assert not np.allclose(reward.predict(boxes), reward.predict(moved))


@pytest.mark.filterwarnings("ignore:overflow encountered in cast")
@pytest.mark.parametrize(
    "boxes, mask, message",
    [
        (np.zeros((3, 4)), None, r"shape \(B, 3, 4\)"),
        (np.zeros((1, 2, 4)), None, r"shape \(B, 3, 4\) for nodes \['gripper', 'object', 'goal'\]"),
        (np.full((1, 3, 4), np.nan), None, "NaN"),
        (np.zeros((2, 3, 4)), np.ones((2, 2), bool), r"mask must have shape \(2, 3\)"),
        (np.zeros((2, 3, 4)), np.ones((2, 3)), "mask must be a boolean array"),
        (np.zeros((1, 3, 4), bool), None, "boxes must be real numbers .* got dtype bool"),
        (np.zeros((1, 3, 4), complex), None, "boxes must be real numbers .* got dtype complex128"),
        (None, None, "boxes must be real numbers .* got dtype object"),
        (np.full((1, 3, 4), 1e300), None, "NaN or infinity \\(or numbers beyond float32's range\\)"),
    ],
)
def test_reward_rejects_bad_input(boxes, mask, message):
    with pytest.raises(ValueError, match=message):
        LearnedReward(small_checkpoint()).predict(boxes, mask)


def test_empty_graph_gives_the_documented_fixed_reward():
    checkpoint = small_checkpoint()
    reward = LearnedReward(checkpoint)
    r = reward.predict(np.zeros((2, 3, 4), np.float32), np.zeros((2, 3), bool))
    expected = -float(checkpoint.goal_embedding.norm()) / checkpoint.scale["l2"]  # a zero embedding: -|g| / c
    np.testing.assert_allclose(r, [expected, expected], rtol=1e-5)


@pytest.mark.filterwarnings("ignore:overflow encountered", "ignore:invalid value encountered")
def test_an_embedding_that_overflows_is_refused_not_returned():
    checkpoint = small_checkpoint()
    with torch.no_grad():
        for parameter in checkpoint.encoder.phi_aggregate.parameters():
            parameter.mul_(3e38)  # finite weights whose activations overflow float32
    reward = LearnedReward(checkpoint)
    boxes, _ = frames(count=2)
    for batch in (boxes[:1], boxes):
        with pytest.raises(ValueError, match="the embedding is not finite for finite boxes"):
            reward.embed(batch)
        with pytest.raises(ValueError, match="the reward is not finite"):
            reward.predict(batch)


@pytest.mark.parametrize("model", ["interaction", "mlp"])
def test_empty_batch_gives_no_rewards(model):
    reward = LearnedReward(small_checkpoint(model))
    assert reward.predict(np.zeros((0, 3, 4), np.float32)).shape == (0,)
    assert reward.embed(np.zeros((0, 3, 4), np.float32), np.zeros((0, 3), bool)).shape == (0, 8)


@pytest.mark.parametrize("value", [84.0, -3.0, 3e38])
def test_boxes_that_are_not_normalised_are_refused(value):
    boxes, _ = frames(count=2)
    boxes = boxes.copy()
    boxes[1, 0, 2] = value  # pixel coordinates, or a value that would overflow to NaN
    with pytest.raises(ValueError, match=r"boxes must be normalised image coordinates in \[0, 1\]"):
        LearnedReward(small_checkpoint()).predict(boxes)


def test_inverted_boxes_of_visible_nodes_are_refused():
    boxes, _ = frames(count=3)
    reward = LearnedReward(small_checkpoint())
    xywh = boxes.copy()
    xywh[2, 1] = [0.5, 0.5, 0.1, 0.1]  # (x, y, width, height) passed as corners
    with pytest.raises(ValueError, match=r"visible node 'object' in frame 2 has x2 < x1 or y2 < y1"):
        reward.predict(xywh)
    mask = np.ones((3, 3), bool)
    mask[2, 1] = False  # a hidden node's box is ignored, whatever it holds
    np.testing.assert_array_equal(reward.predict(xywh, mask), reward.predict(boxes, mask))


@pytest.mark.filterwarnings("ignore:overflow encountered")
@pytest.mark.parametrize("node, coordinate, value, message", [
    (0, 2, 84.0, "must be normalised image coordinates"), (1, 0, -3.0, "must be normalised image coordinates"),
    (2, 1, np.nan, "NaN or infinity"), (0, 3, np.inf, "NaN or infinity"),
    (1, 2, 0.0, "visible node 'object' in frame 0 has x2 < x1"),
])
def test_one_frame_is_checked_as_a_batch_is(node, coordinate, value, message):
    # A single frame (the RL step) is checked on Python floats first: the same rules.
    boxes, _ = frames(count=2)
    boxes = np.ascontiguousarray(boxes[:1])
    boxes[0, 1] = [0.5, 0.5, 0.6, 0.6]
    boxes[0, node, coordinate] = value
    reward = LearnedReward(small_checkpoint())
    for batch in (boxes, np.repeat(boxes, 2, axis=0)):
        with pytest.raises(ValueError, match=message):
            reward.predict(batch)
    if "x2 < x1" in message:  # a hidden node's inverted box is no error, one frame or many
        mask = np.array([[True, False, True]])
        assert reward.predict(boxes, mask).shape == (1,) and reward.predict(np.repeat(boxes, 2, 0),
                                                                           np.repeat(mask, 2, 0)).shape == (2,)


def test_a_reward_that_overflows_float32_is_refused():
    checkpoint = small_checkpoint()
    with torch.no_grad():
        checkpoint.goal_embedding.fill_(1e30)  # finite, and its squared distance overflows float32
    for count in (1, 2):  # the one-frame kernel and numpy's encoder
        boxes, _ = frames(count=count)
        with pytest.raises(ValueError, match="the reward is not finite"):
            LearnedReward(checkpoint).predict(boxes)


def test_rewards_of_embeddings_do_not_depend_on_the_batch_they_come_in():
    reward = LearnedReward(small_checkpoint())
    embeddings = np.random.default_rng(0).normal(0.0, 3.0, (500, 8)).astype(np.float32)
    for distance in ("l2", "squared"):
        batched = reward.rewards_from_embeddings(embeddings, distance)
        one_by_one = np.concatenate([reward.rewards_from_embeddings(e[None], distance) for e in embeddings])
        np.testing.assert_array_equal(one_by_one, batched)


def test_finite_rewards_whose_float32_sum_overflows_are_not_refused():
    reward = LearnedReward(small_checkpoint(), distance="squared")
    # Squared distances of 8e36 / the scale: each reward about -3e37, their sum beyond float32's 3.4e38.
    embeddings = np.full((200, 8), 1e18 * np.sqrt(reward.scale), np.float32)
    rewards = reward.rewards_from_embeddings(embeddings)
    assert np.isfinite(rewards).all() and not np.isfinite(rewards.sum())


def test_rewards_from_embeddings_checks_its_input():
    reward = LearnedReward(small_checkpoint())
    with pytest.raises(ValueError, match=r"embeddings must have shape \(B, 8\), got \(2, 1\)"):
        reward.rewards_from_embeddings(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="NaN or infinity"):
        reward.rewards_from_embeddings(np.full((2, 8), np.nan))
    with pytest.raises(ValueError, match="the reward is not finite"):
        reward.rewards_from_embeddings(np.full((2, 8), 1e30))  # finite float32, squared distance overflows
    # One frame's kernel, numpy's encoder, torch's: the same numbers as predict's, not merely close ones.
    for count in (1, 2, 200):
        boxes, mask = frames(count=count)
        if count == 1:
            mask = None  # every node visible: the one-frame kernel
        for distance in ("l2", "squared"):
            predicted = LearnedReward(reward.checkpoint, distance=distance).predict(boxes, mask)
            np.testing.assert_array_equal(reward.rewards_from_embeddings(reward.embed(boxes, mask), distance),
                                          predicted)


def test_predict_video_reorders_nodes_by_name():
    reward = LearnedReward(small_checkpoint())
    video = push_videos(1, seed=4)[0]
    reordered = video.select_nodes(("goal", "gripper", "object"))
    # Bit for bit, although the reordered boxes are not in C order (their features were
    # once, and took another BLAS kernel: 1 ulp apart on an AMD EPYC).
    assert not reordered.select_nodes(reward.node_names).boxes.flags.c_contiguous
    np.testing.assert_array_equal(reward.predict_video(reordered), reward.predict(video.boxes, video.mask))


# --------------------------------------------------------------------------- trained checkpoint


def test_trained_goal_and_scale_come_from_clean_training_videos(trained, demo_dir):
    config, path = trained
    assert config.augment.vflip_prob > 0 and config.augment.shift_prob > 0, "training ran with augmentation"
    reward = LearnedReward.load(path)
    meta = reward.checkpoint.provenance
    by_name = {v.name: v for v in load_dataset(demo_dir)}
    train_videos = [by_name[n] for n in meta["data"]["train_videos"]]
    assert len(train_videos) == 20
    lasts = reward.embed(np.stack([v.boxes[-1] for v in train_videos]), np.stack([v.mask[-1] for v in train_videos]))
    np.testing.assert_allclose(reward.checkpoint.goal_embedding, lasts.mean(0), rtol=1e-4, atol=1e-5)
    first_boxes = np.stack([v.boxes[0] for v in train_videos])
    first_mask = np.stack([v.mask[0] for v in train_videos])
    # by construction the mean first-frame reward over the training videos is exactly -1, in both forms
    for distance in ("l2", "squared"):
        start = LearnedReward.load(path, distance=distance).predict(first_boxes, first_mask)
        assert start.mean() == pytest.approx(-1.0, abs=1e-4)


# --------------------------------------------------------------------------- hostile headers and paths


def hostile_sparse_file(path, tensor_bytes=2 * 2**30):
    """A shipped reward's metadata over a header whose first weight claims ``tensor_bytes``:
    a sparse file of about 8 KB on disk (issue 25's probe)."""
    shipped = Path(__file__).resolve().parents[2] / "reward_models" / "pretrained" / "xarm_push.safetensors"
    raw = shipped.read_bytes()
    size = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8 : 8 + size])
    names = sorted(k for k in header if k != "__metadata__")
    offset = 0
    for name in names:  # the first claims the big tensor; the rest follow it, as safetensors lays them out
        count = tensor_bytes // 4 if name == "encoder.phi_self.0.weight" else int(np.prod(header[name]["shape"]))
        if name == "encoder.phi_self.0.weight":
            header[name]["shape"] = [count // 128, 128]
        header[name]["data_offsets"] = [offset, offset + 4 * count]
        offset += 4 * count
    text = json.dumps(header).encode()
    with open(path, "wb") as fh:
        fh.write(struct.pack("<Q", len(text)) + text)
        fh.truncate(8 + len(text) + offset)  # a hole: no disk, and no memory until read
    return path


def test_a_hostile_header_is_refused_in_milliseconds_without_reading_a_tensor(tmp_path):
    import time
    import tracemalloc

    path = hostile_sparse_file(tmp_path / "hostile.safetensors")
    assert path.stat().st_size > 2 * 2**30 and path.stat().st_blocks * 512 < 64 * 2**10
    tracemalloc.start()
    start = time.perf_counter()
    with pytest.raises(CheckpointError, match=r"hostile\.safetensors: weights do not match .*wrong shapes "
                                              r"\['phi_self\.0\.weight: file \(4194304, 128\) vs model \(128, 7\)'\]"):
        LearnedReward.load(path)
    elapsed = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert elapsed < 0.5, f"refused after {elapsed:.2f} s"
    assert peak < 8 * 2**20, f"{peak / 2**20:.0f} MiB allocated to refuse it"


def test_a_byte_size_that_does_not_fit_the_shape_is_refused_before_reading(tmp_path):
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    raw = path.read_bytes()
    size = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8 : 8 + size])
    header["goal_embedding"]["shape"] = [4]  # its 32 bytes stay: 8 float32, not 4
    text = json.dumps(header).encode()
    path.write_bytes(struct.pack("<Q", len(text)) + text + raw[8 + size :])
    with pytest.raises(CheckpointError, match=r"goal_embedding has shape \(4,\), expected \(8,\)"):
        load_checkpoint(path)
    header["goal_embedding"]["shape"] = [8]
    header["goal_embedding"]["data_offsets"][1] -= 4  # and the next tensor's range starts later
    text = json.dumps(header).encode()
    path.write_bytes(struct.pack("<Q", len(text)) + text + raw[8 + size :])
    with pytest.raises(CheckpointError, match=r"do not tile its data"):
        load_checkpoint(path)


def test_an_architecture_too_big_to_load_is_refused(tmp_path):
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    meta = read_metadata(path)
    meta["model"].update(hidden_size=2**14, embedding_size=2**14)  # 3 GB of weights, file shapes made to match
    encoder = {f"encoder.{k}": torch.zeros(0) for k in load_checkpoint(path).encoder.state_dict()}
    rewrite(path, tensors={**encoder, "goal_embedding": torch.zeros(0)}, metadata=meta)
    with pytest.raises(CheckpointError, match=r"describes a 'interaction' model of [\d,]+ bytes of weights, more than"):
        load_checkpoint(path)


def test_a_header_length_beyond_the_cap_is_refused(tmp_path):
    path = tmp_path / "big.safetensors"
    path.write_bytes(struct.pack("<Q", 2**40) + b"{}")
    with pytest.raises(CheckpointError, match=r"big\.safetensors: not a readable safetensors file.*header claims "
                                              r"1,099,511,627,776 bytes, more than"):
        load_checkpoint(path)


def test_paths_that_are_not_checkpoint_files_are_named_precisely(tmp_path):
    import os
    import threading

    zero = tmp_path / "zero.safetensors"
    zero.symlink_to("/dev/zero")
    with pytest.raises(CheckpointError, match=r"zero\.safetensors: a character device \(a symbolic link to /dev/zero\)"
                                              r", not a checkpoint file"):
        load_checkpoint(zero)
    fifo = tmp_path / "pipe.safetensors"
    os.mkfifo(fifo)
    # Opening a FIFO for reading blocks until a writer comes: the loader must not open it.
    outcome = []
    worker = threading.Thread(target=lambda: outcome.append(_error(load_checkpoint, fifo)), daemon=True)
    worker.start()
    worker.join(5)
    assert not worker.is_alive(), "loading a FIFO blocked"
    assert "pipe.safetensors: a FIFO (named pipe), not a checkpoint file" in outcome[0]
    with pytest.raises(CheckpointError, match=r": a directory, not a checkpoint file.*name the \.safetensors file"):
        load_checkpoint(tmp_path)
    with pytest.raises(CheckpointError, match=r"^no checkpoint path given \(an empty string\)$"):
        LearnedReward.load("")
    with pytest.raises(CheckpointError, match=r"^no checkpoint path given"):
        read_metadata("")
    broken = tmp_path / "broken.safetensors"
    broken.symlink_to(tmp_path / "gone.safetensors")
    with pytest.raises(CheckpointError, match=r"broken\.safetensors: a broken symbolic link \(to '.*gone\.safetensors'\)"):
        load_checkpoint(broken)
    path = save_checkpoint(tmp_path / "r.safetensors", small_checkpoint())
    with pytest.raises(CheckpointError, match=r"no such checkpoint file \(a parent of it is a file\)"):
        load_checkpoint(path / "inside.safetensors")
    link = tmp_path / "link.safetensors"
    link.symlink_to(path)  # a link to a real checkpoint loads
    assert load_checkpoint(link).node_names == NODE_NAMES


def _error(function, *args) -> str:
    try:
        function(*args)
    except CheckpointError as exc:
        return str(exc)
    return "no error"
