"""stable-baselines3 support: the learned reward as a ``VecEnvWrapper``.

    from stable_baselines3.common.env_util import make_vec_env
    from graphirl_envs.sb3 import VecLearnedGraphReward
    venv = VecLearnedGraphReward(make_vec_env("GraphIRL/XArmPush-v0", n_envs=4, env_kwargs={"obs_mode": "state"}))

The encoder runs once per ``step`` for all sub-envs. Wrapping each env in
:class:`~graphirl_envs.wrappers.LearnedGraphReward` instead gives the same rewards,
one encoder call per env. Put a ``VecMonitor`` outside this wrapper: SB3 logs and
``evaluate_policy`` reads its learned-reward returns (it warns that ``make_vec_env``'s
envs already have a ``Monitor``, whose statistics of the env's own reward it then
overrides; harmless). ``VecNormalize`` goes outside too.
"""

from __future__ import annotations

import warnings

import numpy as np

from graphirl_envs.wrappers import load_reward_for
from reward_models.extras import needs_extra

# stable-baselines3 imports torch; the reward itself runs in numpy.
with needs_extra("graphirl_envs.sb3 (stable-baselines3's VecEnv wrapper)"):
    from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor, VecNormalize


def _check_wrapper_order(venv: VecEnv) -> None:
    """Refuse what would make this wrapper's rewards or infos silently wrong, and warn of
    statistics that would sum the env's reward."""
    from graphirl_envs.wrappers import LearnedGraphReward

    inner = venv
    while isinstance(inner, VecEnvWrapper):
        if isinstance(inner, VecLearnedGraphReward):
            raise ValueError("the vector env already has a VecLearnedGraphReward inside; wrap it once")
        if isinstance(inner, VecNormalize) and inner.norm_reward:
            # Its normalised env reward would be replaced, and reported as info["env_reward"].
            raise ValueError("VecNormalize(norm_reward=True) inside VecLearnedGraphReward normalises the env's "
                             "reward, which this wrapper replaces: put VecNormalize outside it")
        if isinstance(inner, VecMonitor):
            warnings.warn("VecLearnedGraphReward wraps a VecMonitor, which records the env's own returns: put "
                          "the VecMonitor outside it to log learned-reward returns", stacklevel=3)
        inner = inner.venv
    if any(venv.env_is_wrapped(LearnedGraphReward)):
        raise ValueError("the sub-envs already have a LearnedGraphReward: use them as they are, or this "
                         "wrapper on plain envs")


class VecLearnedGraphReward(VecEnvWrapper):
    """Arguments as :class:`~graphirl_envs.wrappers.LearnedGraphReward`."""

    def __init__(self, venv: VecEnv, checkpoint: str | None = None, distance: str | None = None,
                 device: str = "cpu"):
        super().__init__(venv)
        _check_wrapper_order(venv)
        if venv.has_attr("compute_reward"):
            # HER recomputes rewards with the sub-env's compute_reward, which knows nothing of
            # this wrapper: it would relabel with the env's reward what was stepped with ours.
            raise ValueError("the sub-envs are goal envs with their own compute_reward (HER): give each the "
                             "learned reward itself, LearnedGraphReward(gym.make('GraphIRL/XArmPushGoal-v0')), "
                             "instead of wrapping the vector env")
        (task,) = venv.get_attr("unwrapped", indices=[0])
        self.reward_model = load_reward_for(task, checkpoint, distance, device)

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, env_rewards, dones, infos = self.venv.step_wait()
        boxes = np.stack([info["boxes"] for info in infos])
        visible = np.stack([info["boxes_visible"] for info in infos])
        rewards = self.reward_model.predict(boxes, visible)
        for info, env_reward, reward in zip(infos, env_rewards, rewards):
            info["env_reward"] = float(env_reward)
            info["learned_reward"] = float(reward)
        return obs, rewards.astype(np.float32), dones, infos
