"""Replace an env's reward with a learned image reward (XIRL, TCN or LIFS baselines).

    env = LearnedImageReward(gym.make("GraphIRL/XArmReach-v0", obs_mode="state"), "xirl_reach.safetensors")
    envs = LearnedImageRewardVector(gym.make_vec("GraphIRL/XArmReach-v0", 8), "xirl_reach.safetensors")
    venv = VecLearnedImageReward(make_vec_env(..., wrapper_class=RenderRewardView,
                                              wrapper_kwargs={"size": 112}), "xirl_reach.safetensors")

After each step the wrapper renders the env's third-person view itself (xArm: the
``third_person`` camera; SweepToTop: the allocentric view) at the encoder's size, in
any obs mode (a state-mode env renders for the reward only), and pays
``-||phi(frame) - g|| / c``. The env's own reward stays in ``info["env_reward"]``;
the learned one is also in ``info["learned_reward"]``, as with
:class:`~graphirl_envs.wrappers.LearnedGraphReward`.
"""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium as gym
import numpy as np

from graphirl_envs import pretrained
from graphirl_envs.wrappers import EPISODE_STATISTICS, LearnedGraphReward, _entries

IMAGE_PREFIX = "xirl_"  # the shipped image reward an env gets by default: xirl_<its graph reward's name>


class RewardCamera:
    """The frame an image reward sees of an (unwrapped) env's current state, ``(size, size, 3)`` uint8."""

    def __init__(self, task, size: int):
        from graphirl_envs.sweep.sweep_to_top import SweepToTopEnv
        from graphirl_envs.xarm.base import XArmEnv

        self.task, self.size = task, int(size)
        if isinstance(task, XArmEnv):
            self.kind = "xarm"
        elif isinstance(task, SweepToTopEnv):
            self.kind = "sweep"
        else:
            raise TypeError(f"no reward camera for {type(task).__name__}: image rewards work on the xArm tasks "
                            f"(third_person camera) and SweepToTop (allocentric view)")
        self._world = self._drawing = None

    def __call__(self) -> np.ndarray:
        if self.kind == "xarm":
            return self.task.camera_views(self.size, ("third_person",))["third_person"]
        from graphirl_envs.sweep.render import ALLOCENTRIC_VIEW, SceneDrawing

        world = self.task.world
        if world is not self._world:  # a new episode: its bodies' polygons, once
            self._world, self._drawing = world, SceneDrawing(world)
        return self._drawing.render(ALLOCENTRIC_VIEW, self.size)

    def __getstate__(self) -> dict:  # the drawing is rebuilt from the world after unpickling
        return {"task": self.task, "size": self.size, "kind": self.kind, "_world": None, "_drawing": None}


def default_image_name(task) -> str:
    """The shipped image reward for an unwrapped env: ``xirl_`` + its graph reward's name."""
    return IMAGE_PREFIX + pretrained.default_name(task)


def load_image_reward_for(task, checkpoint: str | None, distance: str | None, device: str):
    """Load an image checkpoint (None: the env's shipped XIRL reward); a graph
    checkpoint is refused with the name of its wrapper."""
    from reward_models.image.reward import ImageReward

    path = pretrained.resolve(default_image_name(task) if checkpoint is None else checkpoint, task)
    return ImageReward.load(path, device=device, distance=distance)


def _check_wrapper_order(env: gym.Env) -> None:
    inner = env
    while isinstance(inner, gym.Wrapper):
        if isinstance(inner, (LearnedImageReward, LearnedGraphReward)):
            raise ValueError(f"{env} already has a {type(inner).__name__} inside; wrap the env with one learned reward")
        if type(inner).__name__ in EPISODE_STATISTICS:
            warnings.warn(f"LearnedImageReward wraps a {type(inner).__name__}, whose episode returns are the env's "
                          "own reward: put the statistics outside it", stacklevel=3)
        inner = inner.env


class LearnedImageReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """The env with its reward replaced by a learned image reward.

    Args:
        env: an xArm or SweepToTop env, in any obs mode.
        checkpoint: ``None`` for the package's shipped XIRL reward of this task
            (``xirl_<graph reward name>``), a shipped name or a path.
        distance: ``"l2"`` or ``"squared"``; ``None`` keeps the checkpoint's default.
        device: torch device for the encoder.
    """

    def __init__(self, env: gym.Env, checkpoint: str | None = None, distance: str | None = None, device: str = "cpu"):
        checkpoint = pretrained.spec_argument(checkpoint)
        _check_wrapper_order(env)
        gym.utils.RecordConstructorArgs.__init__(self, checkpoint=checkpoint, distance=distance, device=device)
        gym.Wrapper.__init__(self, env)
        self.reward_model = load_image_reward_for(env.unwrapped, checkpoint, distance, device)
        self.camera = RewardCamera(env.unwrapped, self.reward_model.image_size)

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        reward = float(self.reward_model.predict(self.camera()[None])[0])
        info["env_reward"] = env_reward
        info["learned_reward"] = reward
        return obs, reward, terminated, truncated, info


class RenderRewardView(gym.Wrapper):
    """Puts the image reward's frame of each step's state in ``info["reward_view"]``,
    rendered inside the sub-env before a vector env resets it: what
    :class:`~graphirl_envs.image_sb3.VecLearnedImageReward` batches."""

    def __init__(self, env: gym.Env, size: int = 112):
        super().__init__(env)
        self.reward_view_size = int(size)
        self.camera = RewardCamera(env.unwrapped, self.reward_view_size)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["reward_view"] = self.camera()
        return obs, reward, terminated, truncated, info


class LearnedImageRewardVector(gym.vector.VectorWrapper):
    """:class:`LearnedImageReward` for a gymnasium vector env: one encoder call per step
    for all sub-envs. Sub-envs are rendered in place (``SyncVectorEnv``) or through
    ``call("camera_views", ...)`` (``AsyncVectorEnv``). Needs the ``NEXT_STEP`` (default)
    or ``DISABLED`` autoreset mode: in ``SAME_STEP`` a sub-env that ended is already reset
    when this wrapper could render it. Arguments as :class:`LearnedImageReward`."""

    def __init__(self, env: gym.vector.VectorEnv, checkpoint: str | None = None, distance: str | None = None,
                 device: str = "cpu"):
        super().__init__(env)
        if env.spec is None:
            raise ValueError("LearnedImageRewardVector needs a vector env made with gym.make_vec (it reads env.spec)")
        self._autoreset_mode = env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
        if self._autoreset_mode == gym.vector.AutoresetMode.SAME_STEP:
            raise ValueError("LearnedImageRewardVector renders the sub-envs after their step; in the SAME_STEP "
                             "autoreset mode an ended sub-env is already reset by then: use NEXT_STEP (the default)")
        wrappers = env.spec.kwargs.get("wrappers") or ()
        if any(isinstance(w, type) and issubclass(w, (LearnedImageReward, LearnedGraphReward)) for w in wrappers):
            raise ValueError("the sub-envs already have a learned reward: use that vector env as it is, or this "
                             "wrapper on plain sub-envs")
        vector_only = {"num_envs", "vectorization_mode", "vector_kwargs", "wrappers"}
        kwargs = {k: v for k, v in env.spec.kwargs.items() if k not in vector_only}
        task = gym.make(dataclasses.replace(env.spec, kwargs={}), **kwargs)
        try:
            self.reward_model = load_image_reward_for(task.unwrapped, pretrained.spec_argument(checkpoint), distance,
                                                      device)
            self._xarm = RewardCamera(task.unwrapped, 32).kind == "xarm"
        finally:
            task.close()
        size = self.reward_model.image_size
        envs = getattr(env.unwrapped, "envs", None)  # SyncVectorEnv's sub-envs, rendered in this process
        self._cameras = None if envs is None else [RewardCamera(e.unwrapped, size) for e in envs]
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        mask = None if options is None else options.get("reset_mask")
        result = self.env.reset(seed=seed, options=options)
        if mask is None:
            self._autoreset[:] = False
        else:
            self._autoreset[mask] = False
        return result

    def _frames(self, which: np.ndarray) -> np.ndarray:
        size = self.reward_model.image_size
        if self._cameras is not None:
            return np.stack([self._cameras[i]() for i in np.flatnonzero(which)])
        views = (self.env.unwrapped.call("camera_views", size, ("third_person",)) if self._xarm
                 else self.env.unwrapped.call("camera_views", size))
        key = "third_person" if self._xarm else "allocentric"
        return np.stack([views[i][key] for i in np.flatnonzero(which)])

    def step(self, actions):
        obs, env_rewards, terminated, truncated, info = self.env.step(actions)
        if "learned_reward" in info:
            raise ValueError("the sub-envs already have a learned reward; wrap plain sub-envs")
        stepped = np.ones(self.num_envs, dtype=bool)
        if self._autoreset_mode == gym.vector.AutoresetMode.NEXT_STEP:
            stepped = ~self._autoreset  # those were reset now: no transition, reward 0 as the env's
            self._autoreset = np.logical_or(terminated, truncated)
        rewards = np.zeros(self.num_envs, dtype=np.float64)
        if stepped.any():
            rewards[stepped] = self.reward_model.predict(self._frames(stepped))
        return obs, rewards, terminated, truncated, dict(info, **_entries(env_rewards, rewards, stepped))

    def call(self, name: str, *args, **kwargs) -> tuple:
        return self.env.unwrapped.call(name, *args, **kwargs)

    def get_attr(self, name: str) -> tuple:
        return self.env.unwrapped.get_attr(name)

    def set_attr(self, name: str, values) -> None:
        self.env.unwrapped.set_attr(name, values)


def __getattr__(name):
    # The stable-baselines3 version lives beside SB3's import, which this module does not need.
    if name == "VecLearnedImageReward":
        from graphirl_envs.image_sb3 import VecLearnedImageReward

        return VecLearnedImageReward
    raise AttributeError(f"module 'graphirl_envs.image_wrappers' has no attribute {name!r}")
