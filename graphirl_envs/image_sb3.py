"""stable-baselines3 support for image rewards: :class:`VecLearnedImageReward`.

    from stable_baselines3.common.env_util import make_vec_env
    from graphirl_envs.image_wrappers import RenderRewardView
    from graphirl_envs.image_sb3 import VecLearnedImageReward
    venv = VecLearnedImageReward(make_vec_env("GraphIRL/XArmReach-v0", n_envs=4, env_kwargs={"obs_mode": "state"},
                                              wrapper_class=RenderRewardView, wrapper_kwargs={"size": 112}),
                                 "xirl_reach.safetensors")

SB3's vector envs reset a sub-env inside ``step`` when it ends, so the frame of its
last state must be rendered inside the sub-env: :class:`RenderRewardView` puts it in
the step's info, and this wrapper scores all sub-envs' frames in one encoder call.
Put ``VecMonitor`` and ``VecNormalize`` outside it.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecNormalize

from graphirl_envs.image_wrappers import LearnedImageReward, RenderRewardView, load_image_reward_for
from graphirl_envs.wrappers import LearnedGraphReward


class VecLearnedImageReward(VecEnvWrapper):
    """Arguments as :class:`~graphirl_envs.image_wrappers.LearnedImageReward`; the
    sub-envs must be wrapped in :class:`RenderRewardView` at the checkpoint's image size."""

    def __init__(self, venv: VecEnv, checkpoint: str | None = None, distance: str | None = None,
                 device: str = "cpu"):
        super().__init__(venv)
        inner = venv
        while isinstance(inner, VecEnvWrapper):
            if isinstance(inner, VecLearnedImageReward):
                raise ValueError("the vector env already has a VecLearnedImageReward inside; wrap it once")
            if isinstance(inner, VecNormalize) and inner.norm_reward:
                raise ValueError("VecNormalize(norm_reward=True) inside VecLearnedImageReward normalises the env's "
                                 "reward, which this wrapper replaces: put VecNormalize outside it")
            inner = inner.venv
        if any(venv.env_is_wrapped(LearnedImageReward)) or any(venv.env_is_wrapped(LearnedGraphReward)):
            raise ValueError("the sub-envs already have a learned reward: use them as they are, or this wrapper "
                             "on plain envs")
        (task,) = venv.get_attr("unwrapped", indices=[0])
        self.reward_model = load_image_reward_for(task, checkpoint, distance, device)
        size = self.reward_model.image_size
        hint = (f"make_vec_env(..., wrapper_class=graphirl_envs.image_wrappers.RenderRewardView, "
                f"wrapper_kwargs={{'size': {size}}})")
        if not all(venv.env_is_wrapped(RenderRewardView)):
            raise ValueError(f"VecLearnedImageReward needs each sub-env's frame before SB3 resets it: wrap the "
                             f"sub-envs in RenderRewardView, {hint}")
        sizes = set(venv.get_attr("reward_view_size"))
        if sizes != {size}:
            raise ValueError(f"the sub-envs render reward views of size {sorted(sizes)}, the checkpoint's encoder "
                             f"takes {size}: {hint}")

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, env_rewards, dones, infos = self.venv.step_wait()
        frames = np.stack([info.pop("reward_view") for info in infos])
        rewards = self.reward_model.predict(frames)
        for info, env_reward, reward in zip(infos, env_rewards, rewards):
            info["env_reward"] = float(env_reward)
            info["learned_reward"] = float(reward)
        return obs, rewards.astype(np.float32), dones, infos
