"""The learned image reward: RGB frames in, one reward per frame out.

    reward = ImageReward.load("xirl_reach.safetensors")
    reward.image_size                 # 112: the side frames are resized to (if they are not)
    r = reward.predict(frames)        # frames (B, H, W, 3) uint8 -> (B,) float32, -||phi(o) - g|| / c

g is the mean embedding of the training videos' last frames, c the mean distance of
their first frames to g (``"squared"``: the mean squared distance), both on clean
(un-augmented) frames, as the graph reward's. Runs without gradients, in eval mode.
"""

from __future__ import annotations

import os

import numpy as np
import torch

from reward_models.checkpoint import DISTANCES
from reward_models.image.checkpoint import ImageRewardCheckpoint, load_image_checkpoint
from reward_models.image.frames import resize_frames, to_tensor


class ImageReward:
    """A trained image encoder plus goal embedding and scale, as a batched numpy reward."""

    def __init__(self, checkpoint: ImageRewardCheckpoint, distance: str | None = None):
        distance = distance or checkpoint.default_distance
        if distance not in DISTANCES:
            raise ValueError(f"distance must be one of {DISTANCES}, got {distance!r}")
        self.checkpoint = checkpoint
        self.encoder = checkpoint.encoder.eval()
        for parameter in self.encoder.parameters():
            parameter.requires_grad_(False)
        self.method: str = checkpoint.method
        self.image_size: int = self.encoder.image_size
        self.embedding_size: int = self.encoder.embedding_size
        self.distance = distance
        self.scale: float = checkpoint.scale[distance]
        self._goal = checkpoint.goal_embedding.detach().float()
        self._device = self._goal.device

    @classmethod
    def load(cls, path: str | os.PathLike, device: str = "cpu", distance: str | None = None) -> "ImageReward":
        return cls(load_image_checkpoint(path, device=device), distance=distance)

    @property
    def metadata(self) -> dict:
        return self.checkpoint.metadata()

    def _checked(self, frames) -> np.ndarray:
        frames = np.asarray(frames)
        if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
            raise ValueError(f"frames must be uint8 RGB images (B, H, W, 3), got {frames.dtype} {frames.shape}")
        return resize_frames(frames, self.image_size)

    def embed(self, frames: np.ndarray) -> np.ndarray:
        """Embeddings ``(B, embedding_size)`` float32 of a batch of frames (any size: resized)."""
        frames = self._checked(frames)
        if len(frames) == 0:
            return np.zeros((0, self.embedding_size), np.float32)
        with torch.inference_mode():
            return self.encoder(to_tensor(frames).to(self._device)).cpu().numpy()

    def rewards_from_embeddings(self, embeddings: np.ndarray) -> np.ndarray:
        distances = np.square(np.asarray(embeddings, np.float32) - self._goal.cpu().numpy()).sum(1)
        if self.distance == "l2":
            distances = np.sqrt(distances)
        rewards = (distances * np.float32(-1.0 / self.scale)).astype(np.float32)
        if not np.isfinite(rewards).all():
            raise ValueError("the image reward is not finite: the encoder's activations overflow float32 "
                             "(check the checkpoint's weights)")
        return rewards

    def predict(self, frames: np.ndarray) -> np.ndarray:
        """Rewards ``(B,)`` float32 of frames ``(B, H, W, 3)`` uint8."""
        return self.rewards_from_embeddings(self.embed(frames))
