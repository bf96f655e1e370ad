"""The base install (no extras): learned rewards in numpy with torch unimportable, and
a message naming the extra wherever one is needed."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# As if the train extra were not installed: importing torch (or what needs it) fails
# the way a missing package does.
BLOCKER = """
import importlib.abc, sys
BLOCKED = {"torch", "stable_baselines3", "tensorboard", "matplotlib", "scipy"}
class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, NotInstalled())
"""

STEPS = """
import json, sys
import gymnasium as gym
import numpy as np
import graphirl_envs
from graphirl_envs.wrappers import LearnedGraphReward, LearnedGraphRewardVector

ENV = "GraphIRL/XArmPush-v0"
env = LearnedGraphReward(gym.make(ENV, obs_mode="state"))
env.reset(seed=0)
actions = np.random.default_rng(0).uniform(-1, 1, (6, *env.action_space.shape)).astype(np.float32)
single = [env.step(a)[1] for a in actions]
envs = LearnedGraphRewardVector(gym.make_vec(ENV, num_envs=3, vectorization_mode="sync", obs_mode="state"))
envs.reset(seed=0)
vector = [envs.step(np.stack([a] * 3))[1].tolist() for a in actions[:4]]
print(json.dumps({"single": single, "vector": vector,
                  "torch": [m for m in ("torch", "reward_models.models", "reward_models.train") if m in sys.modules]}))
"""


def run(code: str, blocked: bool = True) -> subprocess.CompletedProcess:
    source = (BLOCKER if blocked else "") + textwrap.dedent(code)
    return subprocess.run([sys.executable, "-c", source], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_the_wrappers_step_with_torch_unimportable_and_give_torchs_rewards():
    done = run(STEPS)
    assert done.returncode == 0, done.stderr
    without = json.loads(done.stdout.splitlines()[-1])
    assert without["torch"] == [], "nothing torch-based was imported"
    # The same steps where torch can be imported: the same numbers, bit for bit.
    reference = json.loads(run(STEPS, blocked=False).stdout.splitlines()[-1])
    assert without["single"] == reference["single"] and without["vector"] == reference["vector"]
    assert all(r < 0 for r in without["single"]) and np.shape(without["vector"]) == (4, 3)
    # The vector wrapper's first step equals the single env's for the same seed and action.
    np.testing.assert_allclose(without["vector"][0][0], without["single"][0], rtol=1e-6)


def test_the_sb3_wrapper_steps_without_the_torch_encoders():
    # stable-baselines3 itself imports torch, so it is importable here; the reward must
    # still come from numpy: the torch encoders (reward_models.models) are never imported.
    done = run(STEPS.replace("print(json.dumps", "single_env_rewards = single\nprint(json.dumps") + """
from stable_baselines3.common.vec_env import DummyVecEnv
from graphirl_envs.sb3 import VecLearnedGraphReward
venv = VecLearnedGraphReward(DummyVecEnv([lambda: gym.make(ENV, obs_mode="state")]))
venv.seed(0)
venv.reset()
sb3 = [float(venv.step(a[None])[1][0]) for a in actions]
print(json.dumps({"sb3": sb3, "single": single_env_rewards,
                  "models": [m for m in ("reward_models.models", "reward_models.train") if m in sys.modules]}))
""", blocked=False)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.splitlines()[-1])
    assert result["models"] == []
    np.testing.assert_allclose(result["sb3"], result["single"], rtol=1e-6)


def test_what_needs_an_extra_says_which_to_install():
    done = run("""
    from reward_models.extras import MissingExtraError
    for module in ("graphirl_envs.sb3", "reward_models.models", "reward_models.train"):
        try:
            __import__(module)
        except MissingExtraError as exc:
            print(exc)
    from reward_models.reward import LearnedReward
    try:
        LearnedReward.load("reward_models/pretrained/xarm_push.safetensors", device="cuda")
    except MissingExtraError as exc:
        print(exc)
    """)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == 4, done.stdout
    install = "needs the train extra: pip install 'graphirl-envs[train]'"
    assert all(install in line for line in lines), lines
    assert lines[0].startswith("graphirl_envs.sb3") and "device 'cuda'" in lines[3]


def test_a_command_that_needs_an_extra_ends_with_the_message_not_a_traceback(tmp_path):
    commands = {"graphirl-train-reward": ("reward_models.extras import train_reward_command as main", ["--help"]),
                "graphirl": ("graphirl_envs.cli import main", ["train", "--out", str(tmp_path / "run")])}
    for name, (source, argv) in commands.items():
        done = run(f"""
        from {source}
        main({argv!r})
        """)
        assert done.returncode == 1, (name, done.stdout, done.stderr)
        assert "Traceback" not in done.stderr, done.stderr
        message = f"{name}: error: {name} needs the train extra: pip install 'graphirl-envs[train]'"
        assert done.stderr.startswith(message), done.stderr
