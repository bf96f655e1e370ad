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


def test_no_module_imports_graphirl_envs():
    # Read from the source, inside functions too: an import there would only fail when called.
    import ast

    found = []
    for path in sorted((ROOT / "reward_models").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
            found += [f"{path.relative_to(ROOT)}:{node.lineno} {n}" for n in names if n.split(".")[0] == "graphirl_envs"]
    assert found == []


def test_every_module_and_the_shipped_registry_work_without_graphirl_envs(tmp_path):
    done = run_blocked(
        {"graphirl_envs"},
        f"""
        import importlib, pkgutil
        import torch
        torch.set_num_threads(1)
        import reward_models
        names = [m.name for m in pkgutil.walk_packages(reward_models.__path__, "reward_models.")]
        for name in names:
            importlib.import_module(name)
        from reward_models import shipped
        from reward_models.evaluate import main
        from reward_models.synthetic import push_videos
        from reward_models.data import save_video
        import dataclasses
        assert "xarm_push" in shipped.available(), shipped.available()
        path = shipped.resolve("xarm_push")
        r = reward_models.LearnedReward.load(path)
        v = push_videos(1)[0]
        assert r.predict(v.boxes, v.mask).shape == (len(v.boxes),)
        for video in push_videos(3, seed=5):
            save_video({str(tmp_path)!r} + "/" + video.name, dataclasses.replace(video, node_names=r.node_names))
        assert main(["xarm_push", "--data", {str(tmp_path)!r}, "--split", "all", "--stride", "5"]) == 0
        print(len(names) > 10, "graphirl_envs" in sys.modules)
        """,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "True False"


def test_renamed_options_still_work_with_a_warning(capsys):
    """Old spellings of options (``--quiet``, ``--threads``, ``--env``) set the new
    option's value and say what to write instead; they stay out of ``--help``."""
    import argparse

    from reward_models.cli_args import add_renamed_option

    parser = argparse.ArgumentParser(prog="tool")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--torch-threads", type=int, default=1)
    add_renamed_option(parser, "--quiet", "--no-progress", "progress", flag_value=False)
    add_renamed_option(parser, "--threads", "--torch-threads", "torch_threads", type=int)
    assert vars(parser.parse_args([])) == {"progress": True, "torch_threads": 1}
    assert capsys.readouterr().err == ""
    assert vars(parser.parse_args(["--quiet", "--threads", "3"])) == {"progress": False, "torch_threads": 3}
    err = capsys.readouterr().err
    assert "tool: --quiet is deprecated, write --no-progress" in err
    assert "tool: --threads is deprecated, write --torch-threads" in err
    assert "--quiet" not in parser.format_help() and "--threads" not in parser.format_help()
