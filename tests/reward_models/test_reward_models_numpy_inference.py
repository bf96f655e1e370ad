"""The numpy inference path gives the torch forward's numbers."""

from pathlib import Path

import numpy as np
import pytest
import torch

from reward_models.checkpoint import RewardCheckpoint
from reward_models.features import graph_features
from reward_models.models import build_encoder
from reward_models.reward import LearnedReward


@pytest.mark.parametrize("name", ["interaction", "mlp"])
@pytest.mark.parametrize("num_nodes", [1, 2, 3, 5])
@pytest.mark.parametrize("batch", [1, 4, 65])
def test_numpy_forward_matches_torch(name, num_nodes, batch):
    torch.manual_seed(num_nodes)
    encoder = build_encoder(name, num_nodes=num_nodes, hidden_size=16, embedding_size=8).eval()
    features = torch.randn(batch, num_nodes, 4 + num_nodes)
    mask = torch.rand(batch, num_nodes) > 0.3
    mask[:, 0] = True
    mask[-1] = batch == 1  # no node visible (unless that is the only frame)
    numpy_forward = encoder.numpy_forward()
    with torch.no_grad():
        for m in (None, mask):
            expected = encoder(features, m).numpy()
            got = numpy_forward(features.numpy(), None if m is None else m.numpy())
            assert got.dtype == np.float32
            np.testing.assert_allclose(got, expected, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("name", ["interaction", "mlp"])
def test_one_numpy_forward_serves_batches_of_any_size_in_any_order(name):
    # Its ReLUs share one read-only zeros buffer, grown on demand: a buffer too small, or
    # written into, would show as torch's numbers missed after a larger or smaller batch.
    torch.manual_seed(0)
    encoder = build_encoder(name, num_nodes=3, hidden_size=16, embedding_size=8).eval()
    numpy_forward = encoder.numpy_forward()
    for batch in (2, 9, 1, 33, 4, 33, 2):
        features = torch.randn(batch, 3, 7)
        mask = torch.rand(batch, 3) > 0.3
        with torch.no_grad():
            for m in (None, mask):
                np.testing.assert_allclose(numpy_forward(features.numpy(), None if m is None else m.numpy()),
                                           encoder(features, m).numpy(), atol=1e-5, rtol=1e-5)


def test_relu_zeros_are_read_only_and_fit_any_shape():
    from reward_models.inference import _Zeros

    zeros = _Zeros()
    for shape in [(2, 3), (4, 5, 6), (1,), (4, 5, 6), (7,)]:
        like = zeros.like(np.empty(shape, np.float32))
        assert like.shape == shape and not like.any() and not like.flags.writeable
    x = np.array([-1.0, -0.0, 0.0, 2.5, np.nan, -np.inf], np.float32)
    relu = np.maximum(x, zeros.like(x))
    expected = np.maximum(x, 0.0)
    assert relu.tobytes() == expected.tobytes()  # bit for bit, signed zeros and NaN included


@pytest.mark.parametrize("num_nodes", [1, 2, 3, 5])
def test_frame_forward_matches_torch(num_nodes):
    torch.manual_seed(num_nodes)
    encoder = build_encoder("interaction", num_nodes=num_nodes, hidden_size=16, embedding_size=8).eval()
    frame_forward = encoder.numpy_frame_forward()
    rng = np.random.default_rng(num_nodes)
    for _ in range(20):
        corners = rng.uniform(-0.3, 1.0, (num_nodes, 2))
        boxes = np.concatenate([corners, corners + rng.uniform(0.0, 0.5, corners.shape)], axis=-1).astype(np.float32)
        with torch.no_grad():
            expected = encoder(torch.from_numpy(graph_features(boxes[None]))).numpy()[0]
        got = frame_forward(boxes)
        assert got.dtype == np.float32 and got.shape == (8,)
        np.testing.assert_allclose(got, expected, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("distance", ["l2", "squared"])
def test_small_and_large_batches_give_the_same_rewards(distance):
    torch.manual_seed(0)
    encoder = build_encoder("interaction", num_nodes=3, hidden_size=32, embedding_size=16)
    reward = LearnedReward(RewardCheckpoint(encoder, torch.randn(16), {"l2": 2.0, "squared": 3.0}, ("a", "b", "c")),
                           distance=distance)
    rng = np.random.default_rng(0)
    corners = rng.uniform(0, 0.5, (192, 3, 2))
    boxes = np.concatenate([corners, corners + rng.uniform(0.02, 0.4, corners.shape)], axis=-1).astype(np.float32)
    mask = rng.random((len(boxes), 3)) > 0.2
    large = reward.predict(boxes, mask)
    small = np.concatenate([reward.predict(boxes[i : i + 1], mask[i : i + 1]) for i in range(len(boxes))])
    np.testing.assert_allclose(small, large, rtol=1e-5, atol=1e-6)
    # Without a mask every single frame takes the one-frame kernel: compare the frames
    # whose nodes are all visible under the mask too.
    visible = mask.all(1)
    assert 0 < visible.sum() < len(boxes)
    one_by_one = np.concatenate([reward.predict(boxes[i : i + 1]) for i in range(len(boxes))])
    np.testing.assert_allclose(one_by_one[visible], large[visible], rtol=1e-5, atol=1e-6)
    # Both are the formula: -d / c, or -d^2 / c, with d the distance to the goal embedding.
    d = np.linalg.norm(reward.embed(boxes, mask) - reward._goal_np, axis=1)
    expected = -(d**2) / 3.0 if distance == "squared" else -d / 2.0
    np.testing.assert_allclose(large, expected, rtol=1e-5, atol=1e-6)


def test_small_batches_leave_blas_thread_counts_as_they_were():
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_threads():
        return [info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"]

    torch.manual_seed(0)
    encoder = build_encoder("interaction", num_nodes=3, hidden_size=32, embedding_size=16)
    reward = LearnedReward(RewardCheckpoint(encoder, torch.randn(16), {"l2": 2.0, "squared": 3.0}, ("a", "b", "c")))
    # (x1, y1) and (x2, y2) corners in order: each coordinate sorted over the two corners.
    corners = np.sort(np.random.default_rng(0).uniform(0.1, 0.5, (8, 3, 2, 2)), axis=2)
    boxes = corners.reshape(8, 3, 4).astype(np.float32)
    assert blas_threads(), "numpy has a BLAS library threadpoolctl can see"
    during = []
    for kernel in ("_numpy_forward", "_boxes_forward"):  # masked batches, and batches with every node visible
        forward = getattr(reward, kernel)
        setattr(reward, kernel, lambda *args, forward=forward: (during.append(blas_threads()), forward(*args))[1])
    mask = np.ones(boxes.shape[:2], bool)
    mask[0, 1] = False
    for m in (None, mask):
        with threadpool_limits(limits=3, user_api="blas"):  # not the machine's default count
            before = blas_threads()
            assert set(before) == {3}
            reward.predict(boxes, m)
            assert blas_threads() == before
        assert len(during) == 1 and set(during[0]) == {1}, "small batches run on one BLAS thread"
        during.clear()
        with threadpool_limits(limits=3, user_api="blas"):
            reward.predict(np.concatenate([boxes] * 40), None if m is None else np.concatenate([m] * 40))
            assert blas_threads() == before
        assert len(during) == 1 and set(during[0]) == {1}, "and so do whole videos"
        during.clear()


@pytest.mark.parametrize("name", ["interaction", "mlp"])
@pytest.mark.parametrize("num_nodes, hidden, embedding", [(1, 4, 3), (3, 16, 8), (6, 128, 128)])
def test_torch_modules_are_built_from_the_one_architecture_description(name, num_nodes, hidden, embedding):
    from reward_models.inference import weight_shapes

    encoder = build_encoder(name, num_nodes=num_nodes, hidden_size=hidden, embedding_size=embedding)
    assert {k: tuple(v.shape) for k, v in encoder.state_dict().items()} == weight_shapes(
        name, num_nodes, hidden, embedding)


def _is_graph_checkpoint(path: Path) -> bool:
    from reward_models.image.checkpoint import is_image_checkpoint

    return not is_image_checkpoint(path)


SHIPPED = sorted(p for p in (Path(__file__).resolve().parents[2] / "reward_models" / "pretrained").glob("*.safetensors")
                 if _is_graph_checkpoint(p))  # the graph rewards (image rewards have tests of their own)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_rewards_in_numpy_match_the_torch_encoder_at_every_batch_size(path):
    """predict (numpy) against the torch module's embeddings: every batch size from 1 to
    200 for a reward of each model (masked frames), some sizes for the rest."""
    reward = LearnedReward.load(path)
    module = build_encoder(**reward.encoder.config())
    module.load_state_dict({k: torch.from_numpy(v) for k, v in reward.encoder.state_dict().items()})
    module.eval()
    rng = np.random.default_rng(len(path.stem))
    nodes = reward.num_nodes
    corners = rng.uniform(0.0, 0.8, (200, nodes, 2))
    boxes = np.concatenate([corners, corners + rng.uniform(0.01, 0.2, corners.shape)], axis=-1).astype(np.float32)
    mask = rng.random((200, nodes)) > 0.15
    mask[::3] = True  # every third frame fully visible: the one-frame kernel's case at batch 1
    goal = reward.checkpoint.goal_embedding.astype(np.float64)
    for m in (None, mask):
        with torch.no_grad():
            features = torch.from_numpy(graph_features(boxes, m))
            psi = module(features, None if m is None else torch.from_numpy(m)).double().numpy()
        distance = np.linalg.norm(psi - goal, axis=1)
        expected = -(distance**2 if reward.distance == "squared" else distance) / reward.scale
        every_size = m is not None and path.stem in ("xarm_push", "xarm_push_mlp")
        for batch in range(1, 201) if every_size else (1, 2, 8, 64, 65, 200):
            got = reward.predict(boxes[:batch], None if m is None else m[:batch])
            np.testing.assert_allclose(got, expected[:batch], rtol=1e-5, atol=1e-6,
                                       err_msg=f"batch {batch}, {'masked' if m is not None else 'no mask'}")


def test_the_torch_device_path_gives_the_numpy_embeddings():
    # device="cuda" runs the encoder through this function; here on torch's CPU device.
    from reward_models.reward import _torch_forward

    reward = LearnedReward.load(SHIPPED[0])
    rng = np.random.default_rng(0)
    corners = rng.uniform(0.0, 0.8, (20, reward.num_nodes, 2))
    boxes = np.concatenate([corners, corners + 0.1], axis=-1).astype(np.float32)
    mask = rng.random((20, reward.num_nodes)) > 0.2
    features = graph_features(boxes, mask)
    np.testing.assert_allclose(_torch_forward(reward.encoder, torch.device("cpu"))(features, mask),
                               reward.embed(boxes, mask), rtol=1e-5, atol=1e-5)
    assert LearnedReward.load(SHIPPED[0], device="cpu:0").device == "cpu"  # a CPU device: numpy


def _random_boxes(rng, frames, nodes):
    corners = rng.uniform(-0.3, 1.0, (frames, nodes, 2))
    return np.concatenate([corners, corners + rng.uniform(0.0, 0.5, corners.shape)], axis=-1).astype(np.float32)


@pytest.mark.parametrize("num_nodes", [1, 2, 3, 5])
def test_boxes_forward_matches_torch_for_batches_of_any_size_in_any_order(num_nodes):
    # Its buffers are reused, grown on demand, and batches above a chunk go through in
    # pieces: a stale or mis-sized buffer would show as torch's numbers missed.
    from reward_models.inference import _CHUNK_FRAMES, numpy_encoder

    torch.manual_seed(num_nodes)
    encoder = build_encoder("interaction", num_nodes=num_nodes, hidden_size=16, embedding_size=8).eval()
    boxes_forward = numpy_encoder(encoder).boxes_forward()
    rng = np.random.default_rng(num_nodes)
    for batch in (2, 9, 3, 2 * _CHUNK_FRAMES + 5, 8, 64, _CHUNK_FRAMES, 2):
        boxes = _random_boxes(rng, batch, num_nodes)
        with torch.no_grad():
            expected = encoder(torch.from_numpy(graph_features(boxes))).numpy()
        got = boxes_forward(boxes)
        assert got.dtype == np.float32 and got.shape == (batch, 8)
        np.testing.assert_allclose(got, expected, atol=1e-5, rtol=1e-5, err_msg=f"batch {batch}")


def test_predict_from_several_threads_at_once_gives_each_its_own_rewards():
    # The fused kernel's buffers are per thread: shared ones would mix the threads' batches.
    from concurrent.futures import ThreadPoolExecutor

    reward = LearnedReward.load(SHIPPED[0])
    rng = np.random.default_rng(0)
    batches = [_random_boxes(rng, batch, reward.num_nodes).clip(0, 1) for batch in (8, 16, 64, 200) * 3]
    expected = [reward.predict(boxes) for boxes in batches]
    with ThreadPoolExecutor(4) as pool:
        for _ in range(5):
            got = list(pool.map(reward.predict, batches))
            for g, e in zip(got, expected):  # another thread's batch would differ by far more than rounding
                np.testing.assert_allclose(g, e, rtol=1e-5, atol=1e-6)
