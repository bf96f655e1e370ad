"""The pixel baselines' losses: shapes, checks, and that each one trains on aligned toy videos."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reward_models.image.encoders import ImageEncoder
from reward_models.image.frames import to_tensor
from reward_models.image.losses import DEFAULT_TEMPERATURE, METHODS, dtw_path, lifs_loss, method_loss, tcn_loss
from reward_models.image.synthetic import moving_square_videos


def test_dtw_path_follows_the_cheapest_monotone_alignment():
    # Two copies of a sequence, the second twice as slow: each frame of the first aligns with its own two.
    a = np.arange(5.0)
    b = np.repeat(a, 2)
    path = dtw_path((a[:, None] - b[None, :]) ** 2)
    assert path[0].tolist() == [0, 0] and path[-1].tolist() == [4, 9]
    assert all(a[i] == b[j] for i, j in path)
    steps = np.diff(path, axis=0)
    assert ((steps >= 0) & (steps <= 1)).all() and (steps.sum(1) >= 1).all()


def test_tcn_loss_is_lower_for_time_ordered_embeddings():
    times = torch.linspace(0, 1, 15)
    ordered = torch.stack([times, times ** 2], -1)[None].repeat(2, 1, 1) * 10
    shuffled = ordered[:, torch.randperm(15, generator=torch.Generator().manual_seed(0))]
    assert tcn_loss(ordered) < tcn_loss(shuffled)


def test_losses_refuse_bad_input():
    with pytest.raises(ValueError, match="more than negative_radius"):
        tcn_loss(torch.zeros(2, 5, 3))
    with pytest.raises(ValueError, match="at least 2"):
        lifs_loss(torch.zeros(1, 5, 3))
    with pytest.raises(ValueError, match="unknown method"):
        method_loss("gcl", torch.zeros(2, 5, 3), torch.zeros(2, 5), temperature=0.1)


@pytest.mark.parametrize("method", METHODS)
def test_each_loss_decreases_on_aligned_moving_square_videos(method):
    torch.manual_seed(0)
    videos = moving_square_videos(6, frames=24, size=32, seed=1)
    encoder = ImageEncoder("small_cnn", embedding_size=8, image_size=32)
    optimiser = torch.optim.Adam(encoder.parameters(), lr=3e-3)
    rng = np.random.default_rng(0)
    losses = []
    for _ in range(40):
        chosen = rng.choice(len(videos), 3, replace=False)
        frames = np.sort(rng.choice(24, 12, replace=False))
        images = torch.stack([to_tensor(videos[i][frames]) for i in chosen])
        times = torch.from_numpy(np.tile(frames / 23.0, (3, 1)).astype(np.float32))
        embeddings = encoder(images.flatten(0, 1)).reshape(3, 12, -1)
        loss = method_loss(method, embeddings, times, temperature=DEFAULT_TEMPERATURE[method])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
    assert np.isfinite(losses).all()
    assert np.mean(losses[-8:]) < 0.8 * np.mean(losses[:8]), losses
