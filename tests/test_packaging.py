"""A wheel built from the repository carries the MJCF assets and the shipped rewards, and
loads them (the learned reward without torch)."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    subprocess.run(
        [sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(out), str(ROOT)],
        check=True,
        capture_output=True,
    )
    (path,) = out.glob("graphirl_envs-*.whl")
    return path


def test_wheel_contains_assets_and_packages(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for scene in ("xarm7.xml", "workspace.xml", "scene_reach.xml", "scene_push.xml", "scene_peg_in_box.xml"):
        assert f"graphirl_envs/assets/xarm7/{scene}" in names
    assert "graphirl_envs/xarm/base.py" in names
    assert "reward_models/__init__.py" in names
    assert not any(name.startswith("tests/") for name in names)
    # Type checkers read the packages' annotations (PEP 561).
    assert {"graphirl_envs/py.typed", "reward_models/py.typed"} <= names
    (metadata,) = [n for n in names if n.endswith(".dist-info/METADATA")]
    text = zipfile.ZipFile(wheel).read(metadata).decode()
    assert "Classifier: Typing :: Typed" in text and "Keywords: " in text
    assert "Provides-Extra: torchrl" in text and "Provides-Extra: rllib" in text


def test_wheel_installed_in_fresh_venv_makes_and_renders_an_env(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run(
        [str(python), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)], check=True
    )
    # Dependencies come from this interpreter's site-packages, appended after the
    # wheel's own install (a plain path line: no .pth there, so no editable install).
    new_site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()
    Path(new_site, "parent_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    script = textwrap.dedent(
        f"""
        import importlib.abc, sys
        class NotInstalled(importlib.abc.MetaPathFinder):  # the base install: no torch (the train extra)
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] == "torch":
                    raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        sys.meta_path.insert(0, NotInstalled())
        import gymnasium as gym, numpy as np, graphirl_envs
        from graphirl_envs.wrappers import LearnedGraphReward
        from graphirl_envs.assets import asset_dir
        assert graphirl_envs.__file__.startswith({new_site!r}), graphirl_envs.__file__
        assert str(asset_dir()).startswith({new_site!r}), asset_dir()
        env = gym.make("GraphIRL/XArmPush-v0")
        obs, _ = env.reset(seed=0)
        assert obs["third_person"].shape == (84, 84, 3) and obs["third_person"].std() > 10
        env = LearnedGraphReward(gym.make("GraphIRL/XArmPush-v0", obs_mode="state"))  # the wheel's shipped reward
        env.reset(seed=0)
        assert -10 < env.step(env.action_space.sample())[1] < 0 and "torch" not in sys.modules
        print("ok")
        """
    )
    # Without PYTHONPATH: one pointing at a source tree would shadow the installed wheel.
    clean_env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    result = subprocess.run([str(python), "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                            env=clean_env)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith("ok")
