"""The policy file of a SAC run, ``policy.safetensors``: the actor's weights and, with
``--normalize-obs``, the state statistics (no pickle). :class:`SavedPolicy` runs a
state policy from it without stable-baselines3; torch is imported on use."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from safetensors import safe_open

if TYPE_CHECKING:
    from graphirl_envs.rl.options import SACArgs

# The obs-normalisation entries of policy.safetensors (save_policy writes, SavedPolicy reads).
NORMALISATION_PREFIX = "obs_normalization."
MEAN_KEY, VAR_KEY = NORMALISATION_PREFIX + "mean", NORMALISATION_PREFIX + "var"
EPSILON_KEY, CLIP_KEY = "obs_normalization_epsilon", "obs_normalization_clip"


class SavedPolicy:
    """The deterministic actor of a state-policy run's ``policy.safetensors``, run
    without stable-baselines3: ``SavedPolicy(path, env.action_space)(obs) -> action``.
    ``predict`` has SB3's signature, so :func:`~graphirl_envs.rl.evaluation.evaluate` takes it as well.

    It rebuilds SB3's actor from the weights (ReLU layers ``latent_pi.*``, then ``mu``
    and tanh), applies the run's obs normalisation if it had one, and maps the squashed
    action onto the action space's bounds, as SB3 does, with the same float32 torch ops
    on a batch of one as SB3's ``predict``: contacts amplify any rounding difference,
    and this way a run's final evaluation replays exactly (the tests check it).
    """

    def __init__(self, path: str | Path, action_space):
        import torch

        with safe_open(str(path), "pt") as fh:
            tensors = {k: fh.get_tensor(k) for k in fh.keys()}
            metadata = fh.metadata() or {}
        others = sorted(k for k in tensors if not k.startswith(("latent_pi.", "mu.", "log_std.", NORMALISATION_PREFIX)))
        if others:
            raise ValueError(f"{path}: not a state policy's actor (unexpected tensors {others[:4]}); "
                             f"SavedPolicy runs --policy state runs only")
        if metadata.get("her") == "True":  # its input is a goal dict, not a state vector
            raise ValueError(f"{path}: a --her run's actor (dict observations); SavedPolicy runs state-vector "
                             f"policies only: load the run with stable-baselines3 instead")
        layers = sorted({int(k.split(".")[1]) for k in tensors if k.startswith("latent_pi.")})
        needed = [f"latent_pi.{i}.{p}" for i in layers for p in ("weight", "bias")] + ["mu.weight", "mu.bias"]
        missing = [k for k in needed if k not in tensors]
        if missing:
            raise ValueError(f"{path}: not a whole actor (missing tensors {missing[:4]})")
        # Fresh copies: safetensors hands out views at any offset into the file's buffer, and
        # CPU BLAS kernels can round differently on weights not aligned as torch allocates
        # them (1 ulp in an action on an AMD EPYC, against SB3's own parameters).
        def weight(name: str) -> torch.Tensor:
            return tensors[name].to(torch.float32, copy=True)

        self.layers = [(weight(f"latent_pi.{i}.weight"), weight(f"latent_pi.{i}.bias")) for i in layers]
        self.layers.append((weight("mu.weight"), weight("mu.bias")))
        self.env_id = metadata.get("env_id", "an unrecorded env")
        self.obs_size = int(self.layers[0][0].shape[1])
        self.normalisation = None
        if MEAN_KEY in tensors:
            try:
                epsilon, clip = float(metadata[EPSILON_KEY]), float(metadata[CLIP_KEY])
            except (KeyError, ValueError):
                raise ValueError(f"{path}: obs normalisation statistics without a valid epsilon and clip in its "
                                 f"metadata") from None
            mean, var = tensors[MEAN_KEY].numpy(), tensors.get(VAR_KEY)
            if var is None or mean.shape != (self.obs_size,) or tuple(var.shape) != (self.obs_size,):
                raise ValueError(f"{path}: obs normalisation statistics of shapes {tuple(mean.shape)} and "
                                 f"{None if var is None else tuple(var.shape)} for an actor of {self.obs_size} inputs")
            self.normalisation = (mean, var.numpy(), epsilon, clip)
        self.low, self.high = np.asarray(action_space.low), np.asarray(action_space.high)
        if self.layers[-1][0].shape[0] != self.low.size:
            raise ValueError(f"{path}: the actor has {self.layers[-1][0].shape[0]} action outputs, "
                             f"the action space {action_space} has {self.low.size}")

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        import torch

        x = np.asarray(obs, dtype=np.float64)
        if x.shape != (self.obs_size,):
            raise ValueError(f"observation of shape {x.shape}; this policy (of {self.env_id}) takes one state "
                             f"vector of shape ({self.obs_size},)")
        if self.normalisation is not None:
            mean, var, epsilon, clip = self.normalisation
            x = np.clip((x - mean) / np.sqrt(var + epsilon), -clip, clip)
        with torch.no_grad():
            h = torch.as_tensor(x, dtype=torch.float32).reshape(1, -1)
            for weight, bias in self.layers[:-1]:
                h = torch.relu(torch.nn.functional.linear(h, weight, bias))
            squashed = torch.tanh(torch.nn.functional.linear(h, *self.layers[-1]))[0].numpy()
        return (self.low + 0.5 * (squashed + 1.0) * (self.high - self.low)).astype(np.float32)

    def predict(self, obs, deterministic: bool = True):
        return self(obs), None


def save_policy(path: Path, model, args: SACArgs, normalisation=None) -> None:
    """Write the file :class:`SavedPolicy` reads: the actor's weights and, from a
    VecNormalize ``normalisation``, its observation statistics."""
    import torch
    from safetensors.torch import save_file

    actor = {k: v.detach().cpu().contiguous() for k, v in model.policy.actor.state_dict().items()}
    metadata = {"env_id": args.env_id, "reward": args.reward, "policy": args.policy, "her": str(args.her)}
    if normalisation is not None:
        # The policy's input is (obs - mean) / sqrt(var + epsilon), clipped to +-clip_obs.
        actor[MEAN_KEY] = torch.as_tensor(normalisation.obs_rms.mean, dtype=torch.float64)
        actor[VAR_KEY] = torch.as_tensor(normalisation.obs_rms.var, dtype=torch.float64)
        metadata.update({EPSILON_KEY: str(normalisation.epsilon), CLIP_KEY: str(normalisation.clip_obs)})
    save_file(actor, str(path), metadata=metadata)
    os.chmod(path, 0o644)  # safetensors writes it owner-only; the run's other files are readable by all
