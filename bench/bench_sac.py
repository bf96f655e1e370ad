"""SAC with the env reward, the GraphIRL reward and the MLP-ablation reward: the README's table.

    python bench/bench_sac.py --run                  # every task x reward (long: hours on 2 cores)
    python bench/bench_sac.py --run --tasks reach --seeds 0 1
    python bench/bench_sac.py --table                # the README table and curves.png from the saved results
    python bench/bench_sac.py --run --tasks push --rewards graphirl --variant utd05 --set gradient_steps=2
                                                     # other SAC settings: saved to sac_variants/, not the table

An alias of ``graphirl grid`` (:mod:`graphirl_envs.rl.grid`, on a local Ray) whose records go
to ``bench/results/sac/<task>__<reward>__seed<k>.json``; a run already recorded there
with the same settings and reward weights is skipped. The tasks, their settings
(``TASK_SAC_SETTINGS``) and the table live in :mod:`graphirl_envs.rl.results`; the
table refuses a saved run trained with other settings than the table's.
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

from graphirl_envs.rl.results import REWARDS, TASKS, load_results, plot, table

RESULTS = Path(__file__).resolve().parent / "results" / "sac"
VARIANT_RESULTS = RESULTS.parent / "sac_variants"  # runs with other SAC settings than the table's


def parse_variant(name: str | None, overrides: list[str]) -> tuple[str, dict] | None:
    """``--variant NAME --set gradient_steps=4 net_arch=128,128`` -> (NAME, SACArgs overrides)."""
    import dataclasses

    from graphirl_envs.rl import SACArgs

    if name is None:
        if overrides:
            raise SystemExit("--set needs --variant NAME (variant runs are saved apart from the table's)")
        return None
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name) or ".." in name:
        # It names files in sac_variants/: a "/" or ".." would put them elsewhere (the table's folder, say).
        raise SystemExit(f"--variant {name!r}: use letters, digits, '_', '-' and '.' only")
    fields = {f.name: f for f in dataclasses.fields(SACArgs)}
    values: dict = {}
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or key not in fields:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE with KEY one of {sorted(fields)}")
        default = getattr(SACArgs(), key)
        if isinstance(default, tuple):
            values[key] = tuple(int(v) for v in text.split(","))
        elif isinstance(default, bool):
            values[key] = text.lower() in ("1", "true", "yes")
        elif default is None:  # buffer_size is a number, checkpoint and distance names
            values[key] = int(text) if key == "buffer_size" else text
        else:
            values[key] = type(default)(text)
    return name, values


def run(tasks: list[str], rewards: list[str], seeds: list[int], variant: tuple[str, dict] | None,
        keep: str | None, workers: int) -> None:
    """The runs as a grid on a local Ray with ``workers`` CPUs; failed runs end it with an error."""
    from graphirl_envs.rl import grid

    runs = grid.plan(tasks, [grid.parse_reward(r) for r in rewards], seeds,
                     overrides=None if variant is None else variant[1],
                     variant=None if variant is None else variant[0])
    started = grid.start_ray(num_cpus=workers)
    try:
        with tempfile.TemporaryDirectory() as scratch:
            summary = grid.run_grid(runs, VARIANT_RESULTS if variant else RESULTS, runs_dir=keep or scratch)
    finally:
        if started:
            import ray

            ray.shutdown()
    if summary.failed:
        raise SystemExit("failed runs:\n" + "\n".join(f"  {name}: {error}" for name, error in summary.failed.items()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", action="store_true")
    parser.add_argument("--table", action="store_true")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--rewards", nargs="+", default=list(REWARDS), choices=list(REWARDS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--workers", type=int, default=2, help="runs at a time (Ray CPUs)")
    parser.add_argument("--variant", help="save the runs as this named variant, in sac_variants/")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                        help="SACArgs overrides for a --variant, e.g. gradient_steps=4 net_arch=128,128")
    parser.add_argument("--keep", metavar="DIR", help="keep each run's train_sac output (the policy) in DIR/<run>")
    args = parser.parse_args()
    variant = parse_variant(args.variant, args.set)
    if args.run:
        run(args.tasks, args.rewards, args.seeds, variant, args.keep, args.workers)
    if args.table or not args.run:
        print(table(load_results(RESULTS)))
        plot(load_results(RESULTS), RESULTS / "curves.png")
        print(f"wrote {RESULTS / 'curves.png'}")


if __name__ == "__main__":
    main()
