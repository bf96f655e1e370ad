"""Test-wide settings: headless rendering, one torch thread, shared fixtures on one worker (2-core CI)."""

import os

import pytest

# Before anything imports mujoco (some tests import it directly, not via graphirl_envs).
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

try:
    import torch
except ImportError:  # torch is an optional extra; env tests do not need it
    pass
else:
    torch.set_num_threads(1)


# Tests that share an expensive fixture (generated demonstrations, a built wheel, a
# trained reward) go to one xdist worker under `--dist loadgroup`, so the fixture is
# built once, not once per worker.
SHARED_FIXTURES = ("demo_root", "wheel", "trained")


def pytest_collection_modifyitems(config, items):
    for item in items:
        for name in SHARED_FIXTURES:
            if name in item.fixturenames:
                item.add_marker(pytest.mark.xdist_group(name))
