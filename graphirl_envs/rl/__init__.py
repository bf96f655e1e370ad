"""RL training: stable-baselines3 SAC on a GraphIRL env with the learned graph reward.

    graphirl train --env-id GraphIRL/XArmPush-v0 --total-steps 300000
    graphirl train --env-id GraphIRL/XArmReach-v0 --reward env     # the env's own reward
    graphirl train --policy multiview --total-steps 2000          # image policy

Every ``eval_every`` env steps the deterministic policy runs ``eval_episodes`` episodes
on a separate env and their success rate (``info["episode_success"]``, the paper's
criterion; SweepToTop: the final ``eval_score``) is logged. A run writes to ``out``
``metrics.json``, ``metrics.csv``, ``learning_curve.png``, ``eval.mp4``,
``policy.safetensors`` and ``config.json``; an earlier run's files there are removed
first, and a second run on the same ``out`` meanwhile is refused.

Its modules are :mod:`~graphirl_envs.rl.options` (:class:`SACArgs`, checks, command line),
:mod:`~graphirl_envs.rl.envs` (training and evaluation envs, HER's goal env),
:mod:`~graphirl_envs.rl.policy` (the policy file, :class:`SavedPolicy`),
:mod:`~graphirl_envs.rl.loop` (:func:`train`), :mod:`~graphirl_envs.rl.evaluation`
(evaluations, the video), :mod:`~graphirl_envs.rl.outputs` (the run's files),
:mod:`~graphirl_envs.rl.results` (the SAC results table) and
:mod:`~graphirl_envs.rl.grid` (the experiment grid on Ray). torch and stable-baselines3
(the ``train`` extra) are imported only when training or a saved policy needs them.
"""

from graphirl_envs.rl.evaluation import episode_score, evaluate
from graphirl_envs.rl.loop import main, train
from graphirl_envs.rl.options import SACArgs, check_args, parse_args
from graphirl_envs.rl.policy import SavedPolicy

__all__ = ["SACArgs", "SavedPolicy", "check_args", "episode_score", "evaluate", "main", "parse_args", "train"]
