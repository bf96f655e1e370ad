"""Compatibility module: the goal-conditioned xArm envs live in :mod:`graphirl_envs.xarm.goal`."""

from graphirl_envs.xarm.goal import *  # noqa: F401,F403
