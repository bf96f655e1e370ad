"""Graph features and per-video augmentation."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from reward_models.augment import AugmentConfig, augment_video
from reward_models.features import feature_size, feature_spec, graph_features, swap_nodes


def test_features_of_a_hand_made_frame():
    boxes = np.array([[0.0, 0.0, 0.2, 0.2], [0.4, 0.2, 0.6, 0.4], [0.1, 0.5, 0.1, 0.5]])
    features = graph_features(boxes)
    # centres (0.1, 0.1), (0.5, 0.3), (0.1, 0.5)
    d01 = math.hypot(0.4, 0.2)
    d02 = 0.4
    d12 = math.hypot(0.4, 0.2)
    expected = np.array(
        [
            [0.0, 0.0, 0.2, 0.2, 0.0, d01, d02],
            [0.4, 0.2, 0.6, 0.4, d01, 0.0, d12],
            [0.1, 0.5, 0.1, 0.5, d02, d12, 0.0],
        ]
    )
    assert features.shape == (3, feature_size(3)) == (3, 7)
    assert features.dtype == np.float32
    np.testing.assert_allclose(features, expected, atol=1e-7)


def test_masked_nodes_have_zero_features_and_zero_distances():
    rng = np.random.default_rng(0)
    boxes = rng.uniform(0, 1, size=(4, 3, 4))
    mask = np.array([[1, 1, 1], [1, 0, 1], [0, 0, 1], [1, 1, 0]], dtype=bool)
    features = graph_features(boxes, mask)
    full = graph_features(boxes)
    for t in range(4):
        for i in range(3):
            if not mask[t, i]:
                assert not features[t, i].any()
                assert not features[t, :, 4 + i].any(), "distance to a masked node must be 0"
            else:
                np.testing.assert_array_equal(features[t, i, :4], full[t, i, :4])
                np.testing.assert_array_equal(features[t, i, 4:][mask[t]], full[t, i, 4:][mask[t]])


def test_any_leading_shape_matches_per_frame_features():
    rng = np.random.default_rng(1)
    boxes = rng.uniform(0, 1, size=(2, 5, 4, 4))
    mask = rng.random((2, 5, 4)) > 0.3
    batched = graph_features(boxes, mask)
    assert batched.shape == (2, 5, 4, 8)
    for b in range(2):
        for t in range(5):
            np.testing.assert_array_equal(batched[b, t], graph_features(boxes[b, t], mask[b, t]))


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match=r"\(\.\.\., N, 4\)"):
        graph_features(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="mask must have shape"):
        graph_features(np.zeros((2, 3, 4)), np.ones((2, 2), bool))


def test_feature_spec_names_every_column():
    spec = feature_spec(["gripper", "goal"])
    assert spec["per_node"] == ["x1", "y1", "x2", "y2", "centroid_distance_to:gripper", "centroid_distance_to:goal"]
    assert spec["num_nodes"] == 2 and spec["version"] == 1


# --------------------------------------------------------------------------- augmentation


def video(frames=20, nodes=3, seed=0):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(0.1, 0.6, size=(frames, nodes, 2))
    size = rng.uniform(0.05, 0.2, size=(1, nodes, 2))
    boxes = np.concatenate([lo, lo + size], axis=-1).astype(np.float32)
    return boxes, np.ones((frames, nodes), dtype=bool)


def test_no_augmentation_is_identity():
    boxes, mask = video()
    out_boxes, out_mask = augment_video(boxes, mask, np.random.default_rng(0), AugmentConfig.none())
    np.testing.assert_array_equal(out_boxes, boxes)
    np.testing.assert_array_equal(out_mask, mask)


def test_flips_mirror_every_frame_and_keep_corner_order():
    boxes, mask = video()
    config = AugmentConfig(vflip_prob=1.0, hflip_prob=1.0, shift_prob=0.0)
    out, _ = augment_video(boxes, mask, np.random.default_rng(0), config)
    np.testing.assert_allclose(out[..., 0], 1.0 - boxes[..., 2], atol=1e-6)
    np.testing.assert_allclose(out[..., 2], 1.0 - boxes[..., 0], atol=1e-6)
    np.testing.assert_allclose(out[..., 1], 1.0 - boxes[..., 3], atol=1e-6)
    np.testing.assert_allclose(out[..., 3], 1.0 - boxes[..., 1], atol=1e-6)
    assert (out[..., 2] >= out[..., 0]).all() and (out[..., 3] >= out[..., 1]).all()
    # centre distances are unchanged by a mirror
    np.testing.assert_allclose(graph_features(out)[..., 4:], graph_features(boxes)[..., 4:], atol=1e-6)


def test_shift_is_one_offset_for_all_frames_and_nodes():
    boxes, mask = video()
    config = AugmentConfig(vflip_prob=0.0, shift_prob=1.0)
    offsets = []
    for seed in range(5):
        out, _ = augment_video(boxes, mask, np.random.default_rng(seed), config)
        delta = out - boxes
        np.testing.assert_allclose(delta, np.broadcast_to(delta[0, 0], delta.shape), atol=1e-6)
        dx, dy = delta[0, 0, 0], delta[0, 0, 1]
        assert delta[0, 0, 2] == pytest.approx(dx, abs=1e-6) and delta[0, 0, 3] == pytest.approx(dy, abs=1e-6)
        assert -0.4 - 1e-6 <= dx <= 0.2 + 1e-6 and -0.4 - 1e-6 <= dy <= 0.2 + 1e-6
        offsets.append((dx, dy))
    assert len({round(float(x), 5) for x, _ in offsets}) == 5, "each video should get its own draw"


def test_scale_and_noise_are_per_video_constants():
    boxes, mask = video()
    out, _ = augment_video(boxes, mask, np.random.default_rng(3), AugmentConfig(vflip_prob=0, shift_prob=0, scale_jitter=0.3))
    ratio = (out - 0.5) / (boxes - 0.5)
    np.testing.assert_allclose(ratio, ratio.flat[0], rtol=1e-4)
    assert 0.7 <= ratio.flat[0] <= 1.3 and ratio.flat[0] != pytest.approx(1.0)

    noisy, _ = augment_video(boxes, mask, np.random.default_rng(4), AugmentConfig(vflip_prob=0, shift_prob=0, box_noise_std=0.01))
    delta = noisy - boxes
    assert np.abs(delta).max() > 0
    # the same per-node offset in every frame (small boxes may reorder corners; these do not)
    np.testing.assert_allclose(delta, np.broadcast_to(delta[:1], delta.shape), atol=1e-6)
    assert (noisy[..., 2] >= noisy[..., 0]).all()


def test_node_dropout_hides_whole_nodes_and_never_all():
    boxes, mask = video(nodes=3)
    config = AugmentConfig(vflip_prob=0, shift_prob=0, node_dropout_prob=0.5)
    seen_dropout = False
    for seed in range(40):
        _, out_mask = augment_video(boxes, mask, np.random.default_rng(seed), config)
        per_node = out_mask.all(axis=0) | ~out_mask.any(axis=0)
        assert per_node.all(), "a node is either visible in every frame or hidden in every frame"
        assert out_mask.any(), "at least one node must stay visible"
        seen_dropout |= not out_mask.all()
    assert seen_dropout
    full_drop = AugmentConfig(vflip_prob=0, shift_prob=0, node_dropout_prob=1.0)
    _, kept = augment_video(boxes, mask, np.random.default_rng(0), full_drop)
    assert kept.all(), "dropping every node would leave an empty graph, so nothing is dropped"


def test_node_dropout_never_empties_a_frame_that_showed_a_node():
    boxes, mask = video(nodes=3)
    mask[:] = True
    mask[:5, 1:] = False  # only node 0 is seen in the first five frames
    mask[5:10] = False  # nothing is seen in the next five
    config = AugmentConfig(vflip_prob=0, shift_prob=0, node_dropout_prob=0.5)
    kept_node_0_dropped = 0
    for seed in range(40):
        _, out_mask = augment_video(boxes, mask, np.random.default_rng(seed), config)
        assert out_mask[:5].any(axis=1).all(), "node 0 is all the first frames have"
        assert not out_mask[5:10].any()
        kept_node_0_dropped += int(not out_mask[10:, 0].any())
    assert kept_node_0_dropped == 0
    assert any(not augment_video(boxes, mask, np.random.default_rng(s), config)[1].all(axis=0)[1:].all()
               for s in range(40)), "nodes 1 and 2 can still be dropped"


def test_node_dropout_can_be_limited_to_named_nodes():
    boxes, mask = video(nodes=3)
    names = ("robot", "block", "goal")
    config = AugmentConfig(vflip_prob=0, shift_prob=0, node_dropout_prob=1.0, node_dropout_nodes=("robot",))
    _, out_mask = augment_video(boxes, mask, np.random.default_rng(0), config, names)
    assert not out_mask[:, 0].any() and out_mask[:, 1:].all()
    with pytest.raises(ValueError, match="node_dropout_nodes names \\['hand'\\], which are not nodes"):
        augment_video(boxes, mask, np.random.default_rng(0), replace(config, node_dropout_nodes=("hand",)), names)
    with pytest.raises(ValueError, match="needs the video's node names"):
        augment_video(boxes, mask, np.random.default_rng(0), config)


def test_same_seed_same_augmentation_and_input_untouched():
    boxes, mask = video()
    before = boxes.copy()
    config = AugmentConfig(hflip_prob=0.5, scale_jitter=0.1, box_noise_std=0.01, node_dropout_prob=0.2)
    a = augment_video(boxes, mask, np.random.default_rng(9), config)
    b = augment_video(boxes, mask, np.random.default_rng(9), config)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(boxes, before)


@pytest.mark.parametrize(
    "kwargs",
    [dict(vflip_prob=1.5), dict(shift_low=0.3, shift_high=0.1), dict(scale_jitter=1.0), dict(box_noise_std=-1.0)],
)
def test_bad_augmentation_config_is_rejected(kwargs):
    with pytest.raises(ValueError, match="augmentation"):
        AugmentConfig(**kwargs)


def test_swap_nodes_is_the_features_of_swapped_boxes():
    import torch

    rng = np.random.default_rng(4)
    low = rng.uniform(0, 0.6, (2, 5, 3, 2))
    boxes = np.concatenate([low, low + rng.uniform(0.05, 0.3, low.shape)], axis=-1).astype(np.float32)
    features = graph_features(boxes)
    for first, second in ((0, 1), (0, 2), (2, 1)):
        exchanged = boxes.copy()
        exchanged[..., [first, second], :] = boxes[..., [second, first], :]
        np.testing.assert_allclose(swap_nodes(features, first, second), graph_features(exchanged), atol=1e-6)
        as_tensor = swap_nodes(torch.from_numpy(features), first, second).numpy()
        np.testing.assert_allclose(as_tensor, graph_features(exchanged), atol=1e-6)
    assert not np.allclose(swap_nodes(features, 0, 1), features)
