"""Compatibility module: the experiment grid lives in :mod:`graphirl_envs.rl.grid`;
``python -m graphirl_envs.grid`` runs ``graphirl grid``."""

from graphirl_envs.rl.grid import *  # noqa: F401,F403
from graphirl_envs.rl.grid import main

if __name__ == "__main__":
    main()
