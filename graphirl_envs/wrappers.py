"""Replace an env's reward with the GraphIRL learned reward.

    env = LearnedGraphReward(gym.make("GraphIRL/XArmPush-v0"))            # shipped reward
    envs = LearnedGraphRewardVector(gym.make_vec("GraphIRL/XArmPush-v0", 8))  # one batch per step
    venv = VecLearnedGraphReward(make_vec_env(...))  # stable-baselines3 (graphirl_envs.sb3)

The reward is computed from the simulator's boxes of the post-step state
(``info["boxes"]``, ``info["boxes_visible"]``), so no detector and no rendering is
needed and every obs mode works. The env's own reward stays in
``info["env_reward"]``; the learned one is also in ``info["learned_reward"]``.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings

import gymnasium as gym
import numpy as np

from graphirl_envs import pretrained


class RewardMismatchError(ValueError):
    """The checkpoint was trained on another graph than the env's."""


def load_reward_for(task, checkpoint: str | None, distance: str | None, device: str):
    """Load the checkpoint for an unwrapped env and check that it fits its graph."""
    from reward_models.reward import LearnedReward

    path = pretrained.resolve(checkpoint, task)
    reward = LearnedReward.load(path, device=device, distance=distance)
    env_nodes = tuple(task.node_names)
    if reward.node_names != env_nodes:
        raise RewardMismatchError(
            f"reward {path.name} was trained on nodes {list(reward.node_names)} but "
            f"{type(task).__name__} has nodes {list(env_nodes)}"
            + (" (same nodes, different order)" if sorted(reward.node_names) == sorted(env_nodes) else "")
            + (" (the env's graph_cameras argument chooses the views, node@camera, its graph has)"
               if any("@" in n for n in reward.node_names + env_nodes) else "")
        )
    # The feature layout follows from the node names; loading already refused a file
    # whose stored layout is not this package's.
    return reward


# Wrappers that sum the rewards they see into episode statistics (SB3's Monitor too,
# known by name so that SB3 stays optional): under this one they sum the env's reward.
EPISODE_STATISTICS = ("RecordEpisodeStatistics", "Monitor")
ALREADY_WRAPPED_SUB_ENVS = ("the sub-envs already have a LearnedGraphReward (make_vec(..., wrappers=[...])): use that "
                            "vector env as it is, or this wrapper on plain sub-envs")


def _check_wrapper_order(env: gym.Env) -> None:
    """Refuse a second learned reward under this one (its info["env_reward"] would hold
    the first's learned reward) and warn of episode statistics that would sum the env's."""
    inner = env
    while isinstance(inner, gym.Wrapper):
        if isinstance(inner, LearnedGraphReward):
            raise ValueError(f"{env} already has a LearnedGraphReward inside; wrap the env once")
        if type(inner).__name__ in EPISODE_STATISTICS:
            warnings.warn(
                f"LearnedGraphReward wraps a {type(inner).__name__}, whose episode returns are the env's own "
                "reward, not the learned one. Put the statistics outside: gym.wrappers.RecordEpisodeStatistics("
                "LearnedGraphReward(env)); with stable-baselines3, make_vec_env(..., "
                "wrapper_class=LearnedGraphReward) puts its Monitor inside: use "
                "VecMonitor(VecLearnedGraphReward(make_vec_env(...))) instead",
                stacklevel=3,
            )
        inner = inner.env


class LearnedGraphReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """The env with its reward replaced by a learned graph reward.

    Args:
        env: a GraphIRL env (anything whose info has ``boxes`` and ``boxes_visible``
            and whose unwrapped env has ``node_names``).
        checkpoint: ``None`` for the package's pretrained reward for this task, a
            shipped name (see :func:`graphirl_envs.pretrained.available`) or a path.
        distance: ``"l2"`` or ``"squared"``; ``None`` keeps the checkpoint's default.
        device: ``"cpu"``: numpy inference, no torch needed; a torch device (``"cuda"``)
            runs the encoder in torch (the ``train`` extra).
    """

    def __init__(self, env: gym.Env, checkpoint: str | None = None, distance: str | None = None, device: str = "cpu"):
        checkpoint = pretrained.spec_argument(checkpoint)
        _check_wrapper_order(env)
        gym.utils.RecordConstructorArgs.__init__(self, checkpoint=checkpoint, distance=distance, device=device)
        gym.Wrapper.__init__(self, env)
        self.reward_model = load_reward_for(env.unwrapped, checkpoint, distance, device)

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        reward = float(self.reward_model.predict(info["boxes"][None], info["boxes_visible"][None])[0])
        info["env_reward"] = env_reward
        info["learned_reward"] = reward
        return obs, reward, terminated, truncated, info

    @property
    def compute_reward(self):
        """A goal env's ``compute_reward`` (graphirl_envs.xarm.goal) with this learned reward,
        which HER calls to relabel; other envs have none (AttributeError)."""
        relabel = getattr(self.env.unwrapped, "compute_learned_reward", None)
        if relabel is None:
            raise AttributeError(f"{type(self.env.unwrapped).__name__} is not a goal env: it has no compute_reward")
        return functools.partial(relabel, self.reward_model)


def _entries(env_rewards: np.ndarray, rewards: np.ndarray, present: np.ndarray) -> dict[str, np.ndarray]:
    """A vector info's reward entries, with their "_key" masks, and 0 where a sub-env has
    none, as a vector env fills the entries of sub-envs wrapped one by one: no entries at
    all where none has them (a step on which every sub-env is only being reset)."""
    if not present.any():
        return {}
    if not present.all():
        env_rewards, rewards = np.where(present, env_rewards, 0), np.where(present, rewards, 0.0)
    return {"env_reward": env_rewards, "learned_reward": rewards,
            "_env_reward": present, "_learned_reward": present.copy()}


class LearnedGraphRewardVector(gym.vector.VectorWrapper):
    """:class:`LearnedGraphReward` for a gymnasium vector env: one encoder call per step
    for all sub-envs, in every autoreset mode. Arguments as :class:`LearnedGraphReward`."""

    def __init__(self, env: gym.vector.VectorEnv, checkpoint: str | None = None, distance: str | None = None,
                 device: str = "cpu"):
        super().__init__(env)
        if env.spec is None:
            raise ValueError("LearnedGraphRewardVector needs a vector env made with gym.make_vec (it reads env.spec)")
        # One sub-env made from the same spec, here, tells the task and its graph nodes.
        # From the spec itself, not its id: make_vec also takes specs that are not registered.
        vector_only = {"num_envs", "vectorization_mode", "vector_kwargs", "wrappers"}
        wrappers = env.spec.kwargs.get("wrappers") or ()
        if any(isinstance(w, type) and issubclass(w, LearnedGraphReward) for w in wrappers):
            raise ValueError(ALREADY_WRAPPED_SUB_ENVS)
        kwargs = {k: v for k, v in env.spec.kwargs.items() if k not in vector_only}
        # As keywords to gym.make, not in the spec: make_vec keeps make's own arguments
        # (max_episode_steps, disable_env_checker) there, which the env would refuse.
        task = gym.make(dataclasses.replace(env.spec, kwargs={}), **kwargs)
        try:
            self.reward_model = load_reward_for(task.unwrapped, pretrained.spec_argument(checkpoint), distance, device)
        finally:
            task.close()
        self._autoreset_mode = env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    @property
    def autoreset_mode(self) -> gym.vector.AutoresetMode:
        """The vector env's, as vector envs offer it (TorchRL's GymWrapper reads it)."""
        return self._autoreset_mode

    def reset(self, *, seed=None, options=None):
        mask = None if options is None else options.get("reset_mask")  # the inner reset pops it
        result = self.env.reset(seed=seed, options=options)  # it checks the mask; a failed reset changes nothing
        if mask is None:
            self._autoreset[:] = False
        else:
            self._autoreset[mask] = False
        return result

    def step(self, actions):
        obs, env_rewards, terminated, truncated, info = self.env.step(actions)
        if "learned_reward" in info or "learned_reward" in info.get("final_info", {}):
            raise ValueError(ALREADY_WRAPPED_SUB_ENVS)
        boxes, visible = info["boxes"], info["boxes_visible"]
        ended = None
        if self._autoreset_mode == gym.vector.AutoresetMode.SAME_STEP and "final_info" in info:
            # Sub-envs that ended were reset within this step: info holds their new
            # episode's first frame, final_info the frame the transition ended in.
            ended = info["_final_info"]
            boxes, visible = boxes.copy(), visible.copy()
            boxes[ended] = info["final_info"]["boxes"][ended]
            visible[ended] = info["final_info"]["boxes_visible"][ended]
        rewards = self.reward_model.predict(boxes, visible).astype(np.float64)
        stepped = np.ones(self.num_envs, dtype=bool)
        if self._autoreset_mode == gym.vector.AutoresetMode.NEXT_STEP:
            # A sub-env that ended last step is being reset now; its "transition" is not
            # one, and the env reports 0 for it: so do we. Its info is its reset's, which
            # has no rewards: their masks say so, as with sub-envs wrapped one by one.
            rewards[self._autoreset] = 0.0
            stepped = ~self._autoreset
            self._autoreset = np.logical_or(terminated, truncated)
        if ended is None:
            info = dict(info, **_entries(env_rewards, rewards, stepped))
        else:
            # Their info is their new episode's; their rewards go with the ended step's info
            # in final_info, where sub-envs wrapped one by one put them.
            info = dict(info, **_entries(env_rewards, rewards, ~ended))
            info["final_info"] = dict(info["final_info"], **_entries(env_rewards, rewards, ended))
        return obs, rewards, terminated, truncated, info

    # Forwarded to the sub-envs, as the vector env itself offers them.
    def call(self, name: str, *args, **kwargs) -> tuple:
        return self.env.unwrapped.call(name, *args, **kwargs)

    def get_attr(self, name: str) -> tuple:
        return self.env.unwrapped.get_attr(name)

    def set_attr(self, name: str, values) -> None:
        self.env.unwrapped.set_attr(name, values)
