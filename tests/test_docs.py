"""The documentation site builds strictly, with the API reference and the changelog in it."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_docs_build_strictly(tmp_path):
    site = tmp_path / "site"
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT, capture_output=True, text=True, timeout=300, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert result.returncode == 0, result.stderr[-4000:]
    # mkdocstrings rendered the docstrings (an id per documented object).
    api = {page: (site / "api" / page / "index.html").read_text() for page in ("envs", "wrappers", "reward_models")}
    for page, name in [
        ("envs", "graphirl_envs.xarm.push.XArmPushEnv"),
        ("envs", "graphirl_envs.sweep.sweep_to_top.SweepToTopEnv"),
        ("wrappers", "graphirl_envs.wrappers.LearnedGraphReward"),
        ("reward_models", "reward_models.reward.LearnedReward"),
        ("reward_models", "reward_models.train.TrainConfig"),
    ]:
        assert f'id="{name}"' in api[page], f"{name} missing from the API page {page}"
    # The changelog page is CHANGELOG.md itself, its links rewritten for the site.
    changelog = (site / "changelog" / "index.html").read_text()
    first_entry = next(line for line in (ROOT / "CHANGELOG.md").read_text().splitlines() if line.startswith("## "))
    assert first_entry[3:].split("(")[0].strip() in changelog
    assert 'href="../benchmarks/' in changelog
