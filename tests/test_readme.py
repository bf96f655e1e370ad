"""The README's commands are the ones CI runs."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _ci_commands() -> list[str]:
    lines = (ROOT / ".ci" / "run").read_text().splitlines()
    start = lines.index("# --- README commands ---")
    end = lines.index("# --- end README commands ---")
    commands = [line.strip() for line in lines[start + 1 : end] if line.strip()]
    assert commands, ".ci/run has no commands between its README markers"
    return commands


def test_ci_runs_the_readme_commands_verbatim():
    readme = (ROOT / "README.md").read_text()
    missing = [cmd for cmd in _ci_commands() if cmd not in readme.splitlines()]
    assert not missing, f"commands in .ci/run but not written as lines in README.md: {missing}"


def test_readme_is_a_short_guide_whose_links_resolve():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250, "README.md is a short guide: put reference material under docs/"
    targets = re.findall(r"\]\(([^)\s]+)\)", readme)
    local = [t.split("#")[0] for t in targets if "://" not in t and not t.startswith("#")]
    assert local, "README.md links no docs page"
    missing = [t for t in local if not (ROOT / t).is_file()]
    assert not missing, f"README.md links files that do not exist: {missing}"
