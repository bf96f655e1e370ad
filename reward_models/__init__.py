"""Learned graph rewards for GraphIRL: box videos -> TCC-trained encoder -> reward.

Modules (each documents its interface):

- :mod:`~reward_models.data`: the demonstration format and data-set loader (numpy only:
  writing demonstrations needs no torch), re-exporting :mod:`~reward_models.box_video`
  (the video in memory, validation), :mod:`~reward_models.npz_format` (one ``.npz``
  video) and :mod:`~reward_models.bbox_txt` (the authors' layout);
- :mod:`~reward_models.features`: the node features shared by training and reward;
- :mod:`~reward_models.augment`: per-video box augmentation;
- :mod:`~reward_models.inference`: the encoders' architecture and numpy inference (no torch);
- :mod:`~reward_models.models`: the Spatial Interaction Encoder and the MLP ablation in torch;
- :mod:`~reward_models.tcc`: the temporal cycle-consistency loss variants;
- :mod:`~reward_models.train`: ``TrainConfig``, ``train(config) -> Path`` and the CLI;
  the options in :mod:`~reward_models.train_config`, the held-out split in
  :mod:`~reward_models.splits`;
- :mod:`~reward_models.checkpoint`: safetensors + JSON checkpoints (loading needs no torch);
- :mod:`~reward_models.reward`: ``LearnedReward.load(path).predict(boxes, mask)`` (numpy);
- :mod:`~reward_models.shipped`: the shipped rewards' names and files (``resolve(name)``);
- :mod:`~reward_models.extras`: which extra installs each optional dependency;
- :mod:`~reward_models.atomic`: whole-or-nothing file writes;
- :mod:`~reward_models.evaluate`: alignment metrics, reward curves, plots and the CLI;
- :mod:`~reward_models.synthetic`: toy push videos for tests and benchmarks.

Nothing here imports MuJoCo, pymunk or ``graphirl_envs``. Data, checkpoints and the
reward need numpy only; training, models and evaluation's plots need the ``train``
extra (torch). ``LearnedReward`` below is imported on first use.
"""

from reward_models.data import BoxVideo, DataError, Source, load_dataset, load_video, save_video

__all__ = [
    "BoxVideo",
    "DataError",
    "Source",
    "load_dataset",
    "load_video",
    "save_video",
    "LearnedReward",
]


def __getattr__(name):
    if name == "LearnedReward":
        from reward_models.reward import LearnedReward

        return LearnedReward
    raise AttributeError(f"module 'reward_models' has no attribute {name!r}")
