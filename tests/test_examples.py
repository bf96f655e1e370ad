"""The examples under examples/ run as written (slow: each trains or rolls out).

examples/rllib_sac.py has no test here: ray[rllib] pins another gymnasium than the
test environment's.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow


def run_example(name: str, *args: str) -> dict:
    result = subprocess.run([sys.executable, str(ROOT / "examples" / name), *args], capture_output=True, text=True,
                            timeout=900, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout[result.stdout.index("\n{") + 1:] if not result.stdout.startswith("{")
                      else result.stdout)


def test_own_sb3_code_trains_on_a_reward_id():
    result = run_example("sb3_own_code.py", "--steps", "600", "--n-envs", "2", "--learning-starts", "200",
                         "--eval-episodes", "2")
    assert result["env_id"] == "GraphIRL/XArmReach-GraphIRL-v0" and result["steps"] == 600
    assert result["steps_per_second"] > 0 and 0 <= result["success_rate"] <= 1
    # The policy was trained and scored on the learned reward; the env's own is kept beside it.
    assert result["learned_return"] < 0 and result["learned_return"] != result["env_return"]


def test_torchrl_rolls_out_a_reward_id_alone_and_batched():
    pytest.importorskip("torchrl")
    result = run_example("torchrl_rollout.py", "--steps", "60", "--num-envs", "3")
    assert result["steps"] == 50  # one episode: the rollout stops at its end
    assert result["batch_shape"] == [3, 60] and result["batch_episodes_ended"] == 3
    assert result["batch_reward_is_learned"] and result["batch_reward_is_not_the_env_reward"]
