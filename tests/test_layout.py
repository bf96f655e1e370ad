"""Where things live: the old module paths still give the moved names, and no
graphirl_envs module imports itself back through its top-level imports."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "graphirl_envs"

MOVED = {  # old module -> (new module, names)
    "graphirl_envs.train_sac": ("graphirl_envs.rl", ["SACArgs", "SavedPolicy", "train", "check_args", "parse_args",
                                                     "evaluate", "episode_score", "main"]),
    "graphirl_envs.grid": ("graphirl_envs.rl.grid", ["plan", "parse_reward", "finished", "run_grid", "main", "Run"]),
    "graphirl_envs.sac_results": ("graphirl_envs.rl.results", ["TASKS", "REWARDS", "TASK_SAC_SETTINGS", "table",
                                                               "plot", "load_results", "group"]),
    "graphirl_envs.goal_env": ("graphirl_envs.xarm.goal", ["GoalConditionedPush", "GoalProjector", "XArmGoalEnv",
                                                           "XArmPushGoalEnv", "GOAL_FREE_STATE"]),
}


@pytest.mark.parametrize("old", sorted(MOVED))
def test_the_old_module_paths_give_the_same_objects(old):
    new, names = MOVED[old]
    old_module, new_module = importlib.import_module(old), importlib.import_module(new)
    for name in names:
        assert getattr(old_module, name) is getattr(new_module, name), name


def test_the_train_sac_module_keeps_its_other_public_names():
    from graphirl_envs import rl, train_sac
    from graphirl_envs.rl import envs, loop, outputs, policy

    assert train_sac.make_training_venv is envs.make_training_venv and train_sac.build_sac is loop.build_sac
    assert train_sac.RUN_FILES is outputs.RUN_FILES and train_sac.save_policy is policy.save_policy
    assert train_sac.SavedPolicy.__module__ == "graphirl_envs.rl.policy" and rl.train is loop.train


def test_goal_ids_are_made_from_the_xarm_package():
    import gymnasium as gym

    import graphirl_envs

    for goal_id in graphirl_envs.XARM_GOAL_IDS.values():
        assert gym.spec(goal_id).entry_point.startswith("graphirl_envs.xarm.goal:")


def _top_level_imports(path: Path) -> set[str]:
    """The graphirl_envs modules a module imports when it is imported (not those
    imported inside functions or under TYPE_CHECKING)."""
    tree = ast.parse(path.read_text())
    found = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found |= {f"{node.module}.{alias.name}" for alias in node.names}
    return {name for name in found if name.split(".")[0] == "graphirl_envs"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_graphirl_envs_has_no_import_loop():
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        # A module's own packages are imported before it (a submodule may take names
        # its package defined before importing it), so those edges are left out.
        targets = {t for t in _top_level_imports(path) if t in modules}
        graph[name] = {t for t in targets if t != name and not name.startswith(t + ".")}
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                loop = stack[stack.index(nxt):] + [nxt] if nxt in stack else [node, nxt]
                raise AssertionError(f"import loop: {' -> '.join(loop)}")
            if nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])


def test_old_module_paths_run_as_commands():
    for module in ("graphirl_envs.train_sac", "graphirl_envs.grid"):
        done = subprocess.run([sys.executable, "-m", module, "--help"], cwd=ROOT, capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 0 and "usage:" in done.stdout, (module, done.stderr)
