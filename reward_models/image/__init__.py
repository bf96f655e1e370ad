"""Pixel-based reward baselines (the GraphIRL paper's comparisons): XIRL, TCN, LIFS.

A frame encoder (:mod:`~reward_models.image.encoders`: ResNet-18 or a small CNN, plus
a linear head) is trained on demonstration videos with one of three self-supervised
losses (:mod:`~reward_models.image.losses`), then used as a reward the same way as the
graph encoder: ``r(o) = -||phi(o) - g|| / c``.

- :mod:`~reward_models.image.frames`: reading videos into 112 px frames, augmentation;
- :mod:`~reward_models.image.train`: ``ImageTrainConfig``, ``train`` and the
  ``graphirl-train-image-reward`` command;
- :mod:`~reward_models.image.checkpoint`: safetensors + JSON checkpoints (``kind: image``);
- :mod:`~reward_models.image.reward`: ``ImageReward.load(path).predict(frames)``.

Like the rest of ``reward_models``, nothing here imports ``graphirl_envs``.
"""
