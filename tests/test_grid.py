"""graphirl grid: a tiny grid through a local Ray (started once for the module), its
records and table, a rerun that skips every finished run, and a failing run alone."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
import ray  # noqa: E402

from graphirl_envs.rl import grid  # noqa: E402
from graphirl_envs.cli import main  # noqa: E402

# One Ray for the module: its tests run on one xdist worker.
pytestmark = pytest.mark.xdist_group("ray")
TINY = ["--total-steps", "200", "--eval-every", "200", "--eval-episodes", "2", "--learning-starts", "100",
        "--net-arch", "32", "32", "--progress-every", "0"]
RECORD_KEYS = {"task", "reward", "seed", "checkpoint", "checkpoint_sha256", "config", "evaluations",
               "steps_per_second"}  # those of bench/results/sac/*.json


@pytest.fixture(scope="module")
def local_ray():
    assert grid.start_ray(num_cpus=2)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def tiny_grid(local_ray, tmp_path_factory):
    out = tmp_path_factory.mktemp("grid")
    command = ["grid", "--tasks", "reach", "--rewards", "env", "graphirl", "--seeds", "0", "--out", str(out), *TINY]
    start = time.perf_counter()
    main(command)
    return out, command, time.perf_counter() - start


def test_grid_writes_records_in_the_results_format_and_the_table(tiny_grid):
    out, _, _ = tiny_grid
    names = sorted(p.name for p in out.iterdir())
    assert names == ["curves.png", "reach__env__seed0.json", "reach__graphirl__seed0.json", "runs", "table.md"]
    for reward in ("env", "graphirl"):
        record = json.loads((out / f"reach__{reward}__seed0.json").read_text())
        assert RECORD_KEYS <= set(record)
        assert (record["task"], record["reward"], record["seed"]) == ("reach", reward, 0)
        assert record["config"]["total_steps"] == 200 and record["config"]["net_arch"] == [32, 32]
        assert [e["steps"] for e in record["evaluations"]] == [0, 200]
        assert (record["checkpoint_sha256"] is None) == (reward == "env")
        assert (out / "runs" / f"reach__{reward}__seed0" / "policy.safetensors").is_file()
    table = (out / "table.md").read_text().splitlines()
    assert table[0] == "| task (env steps) | env reward | GraphIRL |"
    assert table[2].startswith("| XArmReach-v0 (200) | ") and table[2].count("(best ") == 2
    assert table[2].count("1 seed)") == 2


def test_a_rerun_skips_every_finished_run(tiny_grid, capsys):
    out, command, first = tiny_grid
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("*.json")}
    start = time.perf_counter()
    main(command)
    again = time.perf_counter() - start
    printed = capsys.readouterr().out
    assert "2 runs, 2 already done" in printed and "0 runs trained, 2 skipped" in printed
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.json")} == before
    assert again < first / 3, (again, first)


def test_a_record_of_other_settings_or_cut_short_is_not_a_finished_run(tiny_grid):
    out, _, _ = tiny_grid
    reward = grid.parse_reward("env")
    (run,) = grid.plan(["reach"], [reward], [0], grid.training_overrides(TINY[:-2]))
    path = out / f"{run.name}.json"
    assert grid.finished(path, run)
    (other,) = grid.plan(["reach"], [reward], [0], {**grid.training_overrides(TINY[:-2]), "gamma": 0.9})
    assert not grid.finished(path, other)
    cut = out / "cut.json"
    cut.write_text(path.read_text()[:200])  # a record written half (never by the grid: it renames whole files)
    assert not grid.finished(cut, run)
    cut.unlink()


def test_a_failing_run_fails_alone(local_ray, tmp_path, capsys):
    missing = tmp_path / "no_such_reward.safetensors"
    with pytest.raises(SystemExit) as stop:
        main(["grid", "--tasks", "reach", "--rewards", "env", f"mine={missing}", "--seeds", "1",
              "--out", str(tmp_path / "out"), *TINY])
    assert stop.value.code == 1
    captured = capsys.readouterr()
    assert "reach__mine__seed1" in captured.err and str(missing) in captured.err
    assert "1 runs trained, 0 skipped (done before), 1 failed" in captured.out
    assert sorted(p.name for p in (tmp_path / "out").glob("*.json")) == ["reach__env__seed1.json"]
    assert "| not run |" in (tmp_path / "out" / "table.md").read_text()


@pytest.mark.parametrize("argv, message", [
    (["--seed", "3"], "use --seeds"),
    (["--env-id", "GraphIRL/XArmPush-v0"], "use --tasks"),
    (["--rewards", "env=a.safetensors"], "not one of"),
    (["--rewards", "a/x.safetensors", "b/x.safetensors"], "its own label"),
    (["--gamma", "x"], "invalid float value"),
])
def test_grid_options_are_checked_before_ray_starts(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as stop:
        grid.main(["--out", str(tmp_path), *argv])
    assert stop.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.slow
def test_a_killed_worker_is_retried_and_its_partial_files_never_read(local_ray, tmp_path):
    """Kill the worker of a run once it has written an evaluation: Ray starts the run
    again, and the record is the retry's whole run."""
    run_dir = tmp_path / "out" / "runs" / "reach__env__seed0"
    killed = []

    def kill_when_started():
        while not (run_dir / "metrics.json").exists():
            time.sleep(0.2)
        for proc in Path("/proc").iterdir():
            try:
                if (proc / "cmdline").read_bytes().startswith(b"ray::reach__env__seed0"):
                    os.kill(int(proc.name), signal.SIGKILL)
                    killed.append(int(proc.name))
            except (OSError, ValueError):
                continue

    killer = threading.Thread(target=kill_when_started, daemon=True)
    killer.start()
    main(["grid", "--tasks", "reach", "--rewards", "env", "--seeds", "0", "--out", str(tmp_path / "out"),
          "--total-steps", "3000", "--eval-every", "1000", "--eval-episodes", "2", "--progress-every", "0"])
    killer.join(timeout=1)
    assert killed
    record = json.loads((tmp_path / "out" / "reach__env__seed0.json").read_text())
    assert [e["steps"] for e in record["evaluations"]] == [0, 1000, 2000, 3000]


def _processes_with(marker: str) -> list[int]:
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if marker.encode() in (proc / "environ").read_bytes():
                found.append(int(proc.name))
        except (OSError, ValueError):
            continue
    return found


@pytest.mark.slow
def test_ctrl_c_keeps_finished_runs_says_how_to_resume_and_leaves_no_ray_behind(tmp_path):
    import subprocess
    import sys
    import uuid

    marker = f"GRAPHIRL_GRID_TEST={uuid.uuid4().hex}"
    env = {**os.environ, marker.split("=")[0]: marker.split("=")[1]}
    out = tmp_path / "out"
    command = [sys.executable, "-m", "graphirl_envs.grid", "--tasks", "reach", "--rewards", "env", "--seeds", "0", "1",
               "2", "--out", str(out), "--num-cpus", "1", *TINY]
    proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    while not list(out.glob("*.json")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, (stdout, stderr)
    assert "resume with the same command" in stderr and "--seeds 0 1 2" in stderr
    kept = sorted(p.name for p in out.glob("*.json"))
    assert 1 <= len(kept) < 3
    time.sleep(2)
    assert _processes_with(marker) == []
