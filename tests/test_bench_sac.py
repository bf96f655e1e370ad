"""bench/bench_sac.py: its argument handling and its runs as the grid's (the runs themselves take hours)."""

import importlib.util
from pathlib import Path

import pytest

BENCH_SAC = Path(__file__).resolve().parent.parent / "bench" / "bench_sac.py"


@pytest.fixture(scope="module")
def bench_sac():
    spec = importlib.util.spec_from_file_location("bench_sac", BENCH_SAC)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", ["x/../../sac/reach", "../sac", "a/b", "..", ".hidden", "a b"])
def test_variant_names_cannot_leave_the_variants_folder(bench_sac, name):
    with pytest.raises(SystemExit, match="use letters, digits"):
        bench_sac.parse_variant(name, [])


def test_variant_overrides_are_parsed_to_sac_argument_types(bench_sac):
    name, values = bench_sac.parse_variant("utd05.b-2", ["gradient_steps=2", "net_arch=128,128", "her=true"])
    assert name == "utd05.b-2" and values == {"gradient_steps": 2, "net_arch": (128, 128), "her": True}
    with pytest.raises(SystemExit, match="expected KEY=VALUE"):
        bench_sac.parse_variant("v", ["no_such_option=1"])


def test_the_recorded_table_runs_are_finished_runs_of_the_grid(bench_sac):
    """bench_sac --run is the grid with the table's settings: every saved record of the
    table counts as finished (same settings and reward weights), so a rerun skips it;
    the runs of the SweepToTop GraphIRL rewards, rebuilt since, are the ones it reruns."""
    from graphirl_envs.rl import grid

    runs = grid.plan(list(grid.TASKS), [grid.parse_reward(r) for r in ("env", "graphirl", "mlp")], [0, 1, 2])
    saved = sorted(p.stem for p in bench_sac.RESULTS.glob("*.json"))
    assert saved and set(saved) <= {run.name for run in runs}
    stale = {name for name in saved if name.startswith("sweep_") and "__graphirl__" in name}
    assert len(stale) == 12  # 4 embodiments x 3 seeds, trained on the earlier weights
    assert sorted(run.name for run in runs if grid.finished(bench_sac.RESULTS / f"{run.name}.json", run)) == \
        sorted(set(saved) - stale)
    (push,) = grid.plan(["push"], [grid.parse_reward("env")], [0], {"gamma": 0.9})
    assert not grid.finished(bench_sac.RESULTS / f"{push.name}.json", push)


def test_variant_runs_are_named_and_recorded_apart_from_the_table(bench_sac):
    from graphirl_envs.rl import grid

    (run,) = grid.plan(["push"], [grid.parse_reward("graphirl")], [1], {"gradient_steps": 2}, variant="utd05")
    assert run.name == "push_utd05__graphirl__seed1" and run.record["variant"] == "utd05"
    assert run.settings["gradient_steps"] == 2 and run.settings["n_steps"] == 3  # the task's settings kept
