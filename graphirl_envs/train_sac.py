"""Compatibility module: SAC training lives in :mod:`graphirl_envs.rl`; this module
re-exports its names, and ``python -m graphirl_envs.train_sac`` runs ``graphirl train``."""

from graphirl_envs.rl.envs import check_env_and_reward, her_env_id, make_env, make_training_venv
from graphirl_envs.rl.evaluation import episode_score, evaluate, identity, write_video
from graphirl_envs.rl.loop import build_sac, main, train
from graphirl_envs.rl.options import POLICIES, REWARDS, SACArgs, check_args, parse_args, replay_buffer_size
from graphirl_envs.rl.outputs import RUN_FILE_CONTENTS, RUN_FILES, plot_curve, reward_used, wrote
from graphirl_envs.rl.policy import (CLIP_KEY, EPSILON_KEY, MEAN_KEY, NORMALISATION_PREFIX, VAR_KEY, SavedPolicy,
                                     save_policy)

__all__ = ["CLIP_KEY", "EPSILON_KEY", "MEAN_KEY", "NORMALISATION_PREFIX", "POLICIES", "REWARDS", "RUN_FILES",
           "RUN_FILE_CONTENTS", "SACArgs", "SavedPolicy", "VAR_KEY", "build_sac", "check_args",
           "check_env_and_reward", "episode_score", "evaluate", "her_env_id", "identity", "main", "make_env",
           "make_training_venv", "parse_args", "plot_curve", "replay_buffer_size", "reward_used", "save_policy",
           "train", "write_video", "wrote"]

if __name__ == "__main__":
    main()
