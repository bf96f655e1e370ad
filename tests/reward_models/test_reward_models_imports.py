"""reward_models stands alone: no MuJoCo, pymunk or graphirl_envs; data, checkpoints and the
reward need no torch."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

BLOCKER = """
import importlib.abc, sys
BLOCKED = {blocked!r}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"blocked import of {{name}}")
for name in list(sys.modules):
    if name.split(".")[0] in BLOCKED:
        del sys.modules[name]
sys.meta_path.insert(0, Block())
"""


def run_blocked(blocked: set[str], body: str) -> subprocess.CompletedProcess:
    code = BLOCKER.format(blocked=sorted(blocked)) + textwrap.dedent(body)
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_everything_works_without_simulators(tmp_path):
    done = run_blocked(
        {"mujoco", "pymunk", "graphirl_envs", "cv2", "gymnasium"},
        f"""
        import torch
        torch.set_num_threads(1)
        import reward_models
        from reward_models import augment, checkpoint, cli_args, data, evaluate, features, models, reward, synthetic, tcc, train
        from reward_models.train import TrainConfig, train as run
        from reward_models.data import save_video
        for v in synthetic.push_videos(4):
            save_video({str(tmp_path)!r} + "/" + v.name, v)
        path = run(TrainConfig(data={str(tmp_path)!r}, output={str(tmp_path / "r.safetensors")!r}, iterations=3,
                               frames_per_video=8, heldout_fraction=0.0, progress=False, tensorboard=False))
        r = reward_models.LearnedReward.load(path)
        print(r.predict(synthetic.push_videos(1)[0].boxes[:2]).shape)
        """,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "(2,)"


def test_data_side_needs_no_torch():
    done = run_blocked(
        {"torch", "mujoco", "pymunk", "graphirl_envs", "matplotlib", "scipy"},
        """
        import reward_models
        from reward_models import augment, checkpoint, data, extras, features, inference, reward, synthetic
        v = synthetic.push_videos(1)[0]
        print(features.graph_features(v.boxes, v.mask).shape)
        r = reward_models.LearnedReward.load("reward_models/pretrained/xarm_push.safetensors")  # numpy inference
        assert r.predict(v.boxes, v.mask).shape == (len(v.boxes),) and "torch" not in sys.modules
        """,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().startswith("(")
