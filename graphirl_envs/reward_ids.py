"""Registered ids with the GraphIRL learned reward built in, for tools that take only an
env id (RLlib's env strings, TorchRL's ``GymEnv``, SB3's ``make_vec_env``, CleanRL's
``--env-id``):

    env = gym.make("GraphIRL/XArmPush-GraphIRL-v0", obs_mode="state")      # LearnedGraphReward inside
    envs = gym.make_vec("GraphIRL/XArmPush-GraphIRL-v0", 8, obs_mode="state")  # one reward call per step

Each id is its base env (``base_id`` in the spec's kwargs) wrapped in
:class:`~graphirl_envs.wrappers.LearnedGraphReward` with the base env's shipped reward
(SweepToTop Diverse: the reward trained in Standard, and the reverse, the paper's
protocol). ``checkpoint``, ``distance`` and ``device`` go to the wrapper, every other
keyword to the base env. ``gym.make_vec`` builds the base env's vector env and wraps it
in :class:`~graphirl_envs.wrappers.LearnedGraphRewardVector`: one encoder call per
step for all sub-envs (``vector_mode="async"`` steps the sub-envs in subprocesses).
"""

from __future__ import annotations

import gymnasium as gym

# The wrapper's own arguments; every other keyword goes to the base env.
WRAPPER_KWARGS = ("checkpoint", "distance", "device")
VECTOR_MODES = ("sync", "async")


def learned_id(base_id: str) -> str:
    """``GraphIRL/XArmPush-v0`` -> ``GraphIRL/XArmPush-GraphIRL-v0``."""
    name, version = base_id.rsplit("-v", 1)
    return f"{name}-GraphIRL-v{version}"


def _split(base_id: str, kwargs: dict) -> tuple[dict, dict]:
    """The wrapper's keywords and the base env's; a keyword that would make the base env
    another registered one (a SweepToTop embodiment) is refused: its reward and time
    limit are the base id's."""
    wrapper = {k: kwargs.pop(k) for k in WRAPPER_KWARGS if k in kwargs}
    defining = gym.spec(base_id).kwargs
    redefined = {k: v for k, v in kwargs.items() if k in defining and v != defining[k]}
    if redefined:
        raise ValueError(f"{learned_id(base_id)} is {base_id} ({defining}) with its reward; {redefined} would make "
                         f"it another env: make that env's -GraphIRL- id instead")
    return wrapper, kwargs


def make_env(base_id: str, **kwargs) -> gym.Env:
    """The entry point of a learned-reward id: the base env, made from its registered
    entry point and kwargs (no TimeLimit: the learned id's own wraps it), in a
    LearnedGraphReward."""
    from gymnasium.envs.registration import load_env_creator

    from graphirl_envs.wrappers import LearnedGraphReward

    wrapper_kwargs, env_kwargs = _split(base_id, kwargs)
    base = gym.spec(base_id)
    creator = base.entry_point if callable(base.entry_point) else load_env_creator(base.entry_point)
    env = creator(**{**base.kwargs, **env_kwargs})
    try:
        return LearnedGraphReward(env, **wrapper_kwargs)
    except BaseException:
        env.close()
        raise


def make_vector_env(base_id: str, num_envs: int = 1, vector_mode: str = "sync", autoreset_mode=None,
                    **kwargs) -> gym.vector.VectorEnv:
    """The vector entry point of a learned-reward id: ``gym.make_vec`` of the base env
    (``vector_mode`` "sync" or "async"; ``autoreset_mode`` as the vector env takes it,
    since ``make_vec`` gives a vector entry point no ``vector_kwargs``) in a
    LearnedGraphRewardVector."""
    from graphirl_envs.wrappers import LearnedGraphRewardVector

    if vector_mode not in VECTOR_MODES:
        raise ValueError(f"vector_mode must be one of {VECTOR_MODES}, got {vector_mode!r}")
    wrapper_kwargs, env_kwargs = _split(base_id, kwargs)
    vector_kwargs = {} if autoreset_mode is None else {"autoreset_mode": gym.vector.AutoresetMode(autoreset_mode)}
    envs = gym.make_vec(base_id, num_envs, vectorization_mode=vector_mode, vector_kwargs=vector_kwargs, **env_kwargs)
    try:
        return LearnedGraphRewardVector(envs, **wrapper_kwargs)
    except BaseException:
        envs.close()
        raise


def register_learned_id(base_id: str, checkpoint: str, max_episode_steps: int) -> str:
    env_id = learned_id(base_id)
    gym.register(
        id=env_id,
        entry_point="graphirl_envs.reward_ids:make_env",
        vector_entry_point="graphirl_envs.reward_ids:make_vector_env",
        kwargs={"base_id": base_id, "checkpoint": checkpoint},
        max_episode_steps=max_episode_steps,
    )
    return env_id
