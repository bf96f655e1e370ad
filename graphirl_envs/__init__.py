"""Gymnasium environments for Graph Inverse Reinforcement Learning (GraphIRL).

Importing the package registers every environment under the ``GraphIRL/`` namespace,
and each once more with its shipped learned reward built in, ``GraphIRL/<Env>-GraphIRL-v0``
(:mod:`graphirl_envs.reward_ids`).
"""

import os
from dataclasses import dataclass

# MuJoCo reads MUJOCO_GL once, when it is first imported: choose the headless EGL
# back end before any submodule can import mujoco, unless the user chose one or a
# display is available.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

from gymnasium.envs.registration import register  # noqa: E402

__version__ = "0.1.0"


@dataclass(frozen=True)
class XArmTask:
    """One xArm task's names, in one place: ``key`` names its demonstration set and data
    folder (``"push"``), ``name`` its registered id without the namespace."""

    key: str
    name: str
    entry_point: str

    @property
    def env_id(self) -> str:
        return f"GraphIRL/{self.name}"

    @property
    def class_name(self) -> str:
        return self.entry_point.rsplit(":", 1)[1]

    @property
    def reward(self) -> str:
        """The shipped GraphIRL reward's name."""
        return f"xarm_{self.key}"


def sweep_reward_name(embodiment: str, trained_in: str) -> str:
    """The shipped SweepToTop reward for ``embodiment`` trained on the other three
    embodiments' demonstrations in variant ``trained_in``."""
    return f"sweep_{embodiment.lower()}_from_{trained_in.lower()}"


XARM_TASKS = {
    task.name: task
    for task in (
        XArmTask("reach", "XArmReach-v0", "graphirl_envs.xarm.reach:XArmReachEnv"),
        XArmTask("push", "XArmPush-v0", "graphirl_envs.xarm.push:XArmPushEnv"),
        XArmTask("peg_in_box", "XArmPegInBox-v0", "graphirl_envs.xarm.peg_in_box:XArmPegInBoxEnv"),
    )
}
for _task in XARM_TASKS.values():
    register(id=_task.env_id, entry_point=_task.entry_point, max_episode_steps=50)

# Goal-conditioned versions (gymnasium-robotics' GoalEnv, for HER): graphirl_envs.xarm.goal.
XARM_GOAL_IDS = {  # XARM_TASKS name -> goal id
    "XArmReach-v0": "GraphIRL/XArmReachGoal-v0",
    "XArmPush-v0": "GraphIRL/XArmPushGoal-v0",
    "XArmPegInBox-v0": "GraphIRL/XArmPegInBoxGoal-v0",
}
for _name, _goal_id in XARM_GOAL_IDS.items():
    _goal_class = XARM_TASKS[_name].class_name.replace("Env", "GoalEnv")
    register(id=_goal_id, entry_point=f"graphirl_envs.xarm.goal:{_goal_class}", max_episode_steps=50)

SWEEP_EMBODIMENTS = ("Gripper", "ShortStick", "MediumStick", "LongStick")
SWEEP_VARIANTS = ("Standard", "Diverse")
# RL in one variant uses the reward trained in the other (the paper's protocol).
SWEEP_REWARD_FROM = {"Standard": "Diverse", "Diverse": "Standard"}
# X-MAGICAL gives the LongStick, which can sweep a whole row at once, half as long.
SWEEP_EPISODE_STEPS = {"Gripper": 100, "ShortStick": 100, "MediumStick": 100, "LongStick": 50}
SWEEP_ID = "GraphIRL/SweepToTop-{embodiment}-{variant}-v0"
SWEEP_IDS = frozenset(SWEEP_ID.format(embodiment=e, variant=v) for e in SWEEP_EMBODIMENTS for v in SWEEP_VARIANTS)
for _embodiment in SWEEP_EMBODIMENTS:
    for _variant in SWEEP_VARIANTS:
        register(
            id=SWEEP_ID.format(embodiment=_embodiment, variant=_variant),
            entry_point="graphirl_envs.sweep.sweep_to_top:SweepToTopEnv",
            kwargs={"embodiment": _embodiment, "variant": _variant},
            max_episode_steps=SWEEP_EPISODE_STEPS[_embodiment],
        )

# The same envs with their shipped learned reward built in (graphirl_envs.reward_ids).
from graphirl_envs.reward_ids import register_learned_id  # noqa: E402

LEARNED_REWARD_IDS = tuple(
    [register_learned_id(task.env_id, task.reward, 50) for task in XARM_TASKS.values()]
    + [register_learned_id(SWEEP_ID.format(embodiment=e, variant=v), sweep_reward_name(e, SWEEP_REWARD_FROM[v]),
                           SWEEP_EPISODE_STEPS[e])
       for e in SWEEP_EMBODIMENTS for v in SWEEP_VARIANTS]
)


def __getattr__(name):
    # The learned-reward wrapper needs torch (the `train` extra): import it on demand
    # so the environments stay usable without torch.
    if name in ("LearnedGraphReward", "LearnedGraphRewardVector"):
        from graphirl_envs import wrappers

        return getattr(wrappers, name)
    if name in ("LearnedImageReward", "LearnedImageRewardVector"):
        from graphirl_envs import image_wrappers

        return getattr(image_wrappers, name)
    raise AttributeError(f"module 'graphirl_envs' has no attribute {name!r}")
