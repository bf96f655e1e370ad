"""Compatibility module: the SAC results table lives in :mod:`graphirl_envs.rl.results`."""

from graphirl_envs.rl.results import *  # noqa: F401,F403
