"""The experiment grid on Ray: every (task, reward, seed) SAC run is one Ray task.

    graphirl grid --tasks reach push --rewards env graphirl mlp --seeds 0 1 2 --out runs/grid
    graphirl grid --tasks push --rewards graphirl mine=rewards/push.safetensors --seeds 0 1 --out runs/mine
    graphirl grid ... --address auto        # a running Ray cluster (`ray start --head` on its head)

Each run holds one CPU (and ``--gpus-per-run`` of a GPU) and trains with
:func:`graphirl_envs.rl.train` in ``OUT/runs/<task>__<reward>__seed<k>/``; the
driver writes its record, in the format of ``bench/results/sac/``, to
``OUT/<task>__<reward>__seed<k>.json`` (a temp file renamed into place, so a record is
whole or absent). Run again, the same command skips every run whose record holds the
same settings and reward weights; the others start again from scratch. At the end:
``OUT/table.md`` (the results table) and ``OUT/curves.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import shlex
import socket
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from graphirl_envs.pretrained import spec_argument
from graphirl_envs.rl.loop import train
from graphirl_envs.rl.options import SACArgs
from graphirl_envs.rl.results import (REWARDS, TASK_SAC_SETTINGS, TASKS, checkpoint_name, group, plot, table,
                                      weights_checksum)
from reward_models.cli_args import add_arguments, unwritable

# Options the grid sets per run itself; the other train_sac options apply to every run.
GRID_SET = {"env_id": "--tasks", "reward": "--rewards", "checkpoint": "--rewards", "seed": "--seeds",
            "out": "--out", "progress": "--progress-every"}
LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
# Settings that do not change a run's result: a record is reused whatever they were.
NOT_SETTINGS = ("out", "progress")


@dataclass(frozen=True)
class Reward:
    """A column of the grid: a shipped reward (``env``, ``graphirl``, ``mlp``) or a
    checkpoint (a shipped name or a file; ``{task}`` in it stands for the task's name)."""

    label: str
    kind: str  # train_sac's reward: "env" or "learned"
    checkpoint: str | None = None  # None: the shipped column's checkpoint for each task
    shipped: str | None = None

    def checkpoint_for(self, task: str) -> str | None:
        if self.shipped is not None:
            return checkpoint_name(task, self.shipped)
        # Absolute: a worker may run in another directory than the driver.
        return spec_argument(self.checkpoint.replace("{task}", task))


def parse_reward(text: str) -> Reward:
    """``env``, ``graphirl``, ``mlp``, a checkpoint (shipped name or file), or ``LABEL=CHECKPOINT``."""
    if text in REWARDS:
        return Reward(text, REWARDS[text]["reward"], shipped=text)
    label, sep, checkpoint = text.partition("=")
    if not sep:
        checkpoint = text
        label = Path(text).name.removesuffix(".safetensors").replace("{task}", "task")
    if not checkpoint:
        raise ValueError(f"reward {text!r}: no checkpoint after '='")
    if not LABEL.fullmatch(label) or "__" in label or label in REWARDS:
        raise ValueError(f"reward {text!r}: its label {label!r} names result files: use letters, digits, '_' "
                         f"(not two in a row), '-' and '.', not one of {list(REWARDS)} (give one as LABEL=FILE)")
    return Reward(label, "learned", checkpoint=checkpoint)


@dataclass(frozen=True)
class Run:
    """One run: its name (the record's file name), train_sac settings (without ``out``)
    and the record's own keys (task, reward, seed, checkpoint, and a variant's name)."""

    name: str
    settings: dict
    record: dict

    def expected_config(self) -> dict:
        """The settings as train_sac records them in a run's ``config``."""
        config = json.loads(json.dumps(dataclasses.asdict(SACArgs(**self.settings)), default=str))
        for key in NOT_SETTINGS:
            config.pop(key, None)
        return config


def plan(tasks: list[str], rewards: list[Reward], seeds: list[int], overrides: dict | None = None,
         variant: str | None = None) -> list[Run]:
    """The runs of a grid: the table's settings per task (its length, evaluation schedule
    and ``TASK_SAC_SETTINGS``), then ``overrides`` (train_sac settings) for all."""
    runs = []
    for task in tasks:
        env_id, steps, every = TASKS[task]
        for reward in rewards:
            for seed in seeds:
                settings = {"env_id": env_id, "reward": reward.kind, "checkpoint": reward.checkpoint_for(task),
                            "total_steps": steps, "eval_every": every, "seed": seed, "video_episodes": 0,
                            **TASK_SAC_SETTINGS.get(task, {}), **(overrides or {}), "progress": False}
                record = {"task": task, "reward": reward.label, "seed": seed, "checkpoint": settings["checkpoint"]}
                if variant is not None:
                    record["variant"] = variant
                runs.append(Run(f"{task}{'' if variant is None else '_' + variant}__{reward.label}__seed{seed}",
                                settings, record))
    names = [run.name for run in runs]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f"two runs would write the same record ({repeated[:3]}): give each reward its own label")
    return runs


def reward_checksum(run: Run) -> str | None:
    """The checksum of the weights a run's reward has here now (None: the env reward)."""
    if run.settings["reward"] != "learned":
        return None
    return weights_checksum(run.record["task"], run.settings["checkpoint"])


def finished(path: Path, run: Run) -> bool:
    """Whether ``path`` holds a record of ``run`` with its settings and its reward's
    current weights (a record that is unreadable or of other settings is not)."""
    try:
        record = json.loads(path.read_text())
        checksum = reward_checksum(run)
    except (OSError, ValueError):  # no record yet, a broken one, or a reward that is not there
        return False
    if not isinstance(record, dict) or not isinstance(record.get("config"), dict):
        return False
    if any(record.get(key) != value for key, value in run.record.items()):
        return False
    config = {key: value for key, value in record["config"].items() if key not in NOT_SETTINGS}
    expected = run.expected_config()
    # Keys a newer train_sac adds to config.json are compared only when both have them.
    same = all(config.get(key, value) == value for key, value in expected.items())
    return same and record.get("checkpoint_sha256") == checksum and bool(record.get("evaluations"))


def write_record(path: Path, record: dict) -> None:
    """Write a record whole or not at all: a temp file beside it, renamed into place."""
    temp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        temp.write_text(json.dumps(record, indent=2) + "\n")
        os.replace(temp, path)
    finally:
        temp.unlink(missing_ok=True)


def _report_progress(name: str, metrics: Path, total_steps: int, every: float, stop: threading.Event) -> None:
    """Print each new evaluation of a run (read from its metrics.json) every ``every`` seconds."""
    seen, started = 0, time.time()
    while not stop.wait(every):
        try:
            if metrics.stat().st_mtime < started:  # a killed attempt's, not yet removed by train_sac
                continue
            evaluations = json.loads(metrics.read_text())["evaluations"]
        except (OSError, ValueError, KeyError):  # not written yet, or caught mid-write
            continue
        if len(evaluations) > seen:
            seen, last = len(evaluations), evaluations[-1]
            print(f"{name}: {last['steps']}/{total_steps} steps, success {last['success_rate']:.2f}, "
                  f"{last['seconds']:.0f} s", flush=True)


def execute(run: Run, run_dir: str, progress_every: float) -> tuple[dict, str]:
    """A Ray task: train one run in ``run_dir``; its record and the host it ran on."""
    start = time.perf_counter()
    stop = threading.Event()
    if progress_every > 0:
        threading.Thread(target=_report_progress, daemon=True,
                         args=(run.name, Path(run_dir) / "metrics.json", run.settings["total_steps"],
                               progress_every, stop)).start()
    try:
        result = train(SACArgs(**run.settings, out=Path(run_dir)))
    finally:
        stop.set()
    result["config"]["out"] = None
    record = {**run.record, "checkpoint_sha256": reward_checksum(run), **result,
              "wall_seconds": time.perf_counter() - start}
    return record, socket.gethostname()


class GridInterrupted(Exception):
    def __init__(self, done: int, total: int):
        super().__init__(f"{done} of {total} runs finished")
        self.done, self.total = done, total


@dataclass
class GridSummary:
    runs: list[Run]
    skipped: list[str]
    finished: list[str]
    failed: dict[str, str]  # run name -> error


def _error_text(exc: Exception) -> str:
    cause = getattr(exc, "cause", None)  # a RayTaskError's own exception, raised in the run
    if isinstance(cause, BaseException):
        return f"{type(cause).__name__}: {cause}"
    return f"{type(exc).__name__}: {str(exc).strip().splitlines()[-1] if str(exc).strip() else ''}"


def run_grid(runs: list[Run], out: Path, runs_dir: Path | None = None, gpus_per_run: float = 0,
             max_retries: int = 3, progress_every: float = 60.0, echo=None) -> GridSummary:
    """Run every run not finished in ``out`` as a Ray task (Ray must be started), write
    each record as it arrives and report each finished run. A worker that dies is
    retried up to ``max_retries`` times; a run that raises fails alone. Ctrl-C cancels
    the runs still going and raises :class:`GridInterrupted`."""
    import ray

    echo = echo or (lambda line: print(line, flush=True))
    out = Path(out).absolute()
    runs_dir = out / "runs" if runs_dir is None else Path(runs_dir).absolute()
    out.mkdir(parents=True, exist_ok=True)
    skipped = [run.name for run in runs if finished(out / f"{run.name}.json", run)]
    todo = [run for run in runs if run.name not in skipped]
    total = len(runs)
    echo(f"grid: {total} runs, {len(skipped)} already done in {out}, {len(todo)} to run")
    if not todo:
        return GridSummary(runs, skipped, [], {})
    task = ray.remote(execute)
    pending = {task.options(num_cpus=1, num_gpus=gpus_per_run, max_retries=max_retries, name=run.name)
               .remote(run, str(runs_dir / run.name), progress_every): run for run in todo}
    done, failed = [], {}
    try:
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            run = pending.pop(ref)
            count = f"[{len(skipped) + len(done) + len(failed) + 1}/{total}]"
            try:
                record, host = ray.get(ref)
            except ray.exceptions.RayError as exc:
                failed[run.name] = _error_text(exc)
                echo(f"{count} {run.name} FAILED: {failed[run.name]}")
                continue
            write_record(out / f"{run.name}.json", record)
            done.append(run.name)
            last = record["evaluations"][-1]
            best = max(e["success_rate"] for e in record["evaluations"])
            echo(f"{count} {run.name}: success {last['success_rate']:.2f} (best {best:.2f}) in "
                 f"{record['wall_seconds']:.0f} s on {host}")
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise GridInterrupted(len(skipped) + len(done), total) from None
    return GridSummary(runs, skipped, done, failed)


def start_ray(address: str | None = None, num_cpus: int | None = None) -> bool:
    """Connect to the cluster at ``address``, or start Ray on this machine with
    ``num_cpus`` (runs at a time; default: all cores), over loopback, without usage
    statistics. False if Ray was running in this process already (left to its owner)."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray

    if ray.is_initialized():
        return False
    if address:
        ray.init(address=address, log_to_driver=True)
    else:
        # _node_ip_address: a local Ray's processes reach each other over loopback, with no network.
        # address="local": a new Ray of this process's own, even where one was started with `ray start`.
        ray.init(address="local", num_cpus=num_cpus or os.cpu_count(), include_dashboard=False, log_to_driver=True,
                 _node_ip_address="127.0.0.1")
    return True


def write_outputs(summary: GridSummary, out: Path, tasks: list[str], labels: list[str]) -> str:
    """The table (also ``OUT/table.md``) and ``OUT/curves.png`` from the grid's records."""
    records = []
    for run in summary.runs:
        path = Path(out) / f"{run.name}.json"
        if run.name in summary.skipped or run.name in summary.finished:
            records.append(json.loads(path.read_text()))
    text = table(group(records), tasks=tasks, rewards=labels)
    (Path(out) / "table.md").write_text(text + "\n")
    if records:
        plot(group(records), Path(out) / "curves.png", tasks=tasks, rewards=labels)
    return text


def training_overrides(argv: list[str]) -> dict:
    """The train_sac options given on the grid's command line (not given: the table's)."""
    parser = argparse.ArgumentParser(prog="graphirl grid", add_help=False, allow_abbrev=False,
                                     usage="graphirl grid [grid options] [graphirl train options]")
    add_arguments(parser, SACArgs)
    fields = [f.name for f in dataclasses.fields(SACArgs)]
    unset = object()  # not a string: argparse passes string defaults through the option's type
    parser.set_defaults(**{name: unset for name in fields})
    values = {key: value for key, value in vars(parser.parse_args(argv)).items() if value is not unset}
    given_by_grid = sorted({GRID_SET[k] for k in values if k in GRID_SET})
    if given_by_grid:
        parser.error(f"the grid sets {', '.join('--' + k.replace('_', '-') for k in values if k in GRID_SET)} "
                     f"per run: use {', '.join(given_by_grid)}")
    return {key: tuple(value) if isinstance(value, list) else value for key, value in values.items()}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graphirl grid", allow_abbrev=False,
        description="Run SAC for every task x reward x seed as Ray tasks; skip the runs already done in --out.",
        epilog="Any `graphirl train` option (see `graphirl train --help`) except --env-id, --reward, "
               "--checkpoint, --seed, --out and --progress applies to every run; an option not given takes "
               "the results table's setting for the task (its length, evaluation schedule and "
               "TASK_SAC_SETTINGS), else train_sac's default. Runs write no eval video unless "
               "--video-episodes says so.")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS), metavar="TASK",
                        help=f"tasks of the results table: {', '.join(TASKS)} (default: all)")
    parser.add_argument("--rewards", nargs="+", default=list(REWARDS), metavar="REWARD",
                        help="env, graphirl, mlp (the shipped rewards), a shipped checkpoint name, a checkpoint "
                             "file, or LABEL=CHECKPOINT; '{task}' in a path stands for the task "
                             "(default: env graphirl mlp)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds (default: 0)")
    parser.add_argument("--out", type=Path, required=True, help="folder of the records, runs, table and curves")
    parser.add_argument("--address", help="a running Ray cluster's address (auto, HOST:6379, ray://HOST:10001); "
                                          "default: start Ray on this machine")
    parser.add_argument("--num-cpus", type=int, help="runs at a time on a Ray started here (default: all cores)")
    parser.add_argument("--gpus-per-run", type=float, default=0.0, help="GPU share each run holds (default 0)")
    parser.add_argument("--max-retries", type=int, default=3,
                        help="times a run whose worker died is started again (default 3)")
    parser.add_argument("--progress-every", type=float, default=60.0,
                        help="seconds between a run's progress lines (0: none; default 60)")
    return parser


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    overrides = training_overrides(rest)
    try:
        import ray  # noqa: F401
    except ImportError:
        parser.error("needs Ray: pip install 'graphirl-envs[grid]'")
    if args.gpus_per_run < 0 or args.max_retries < 0 or (args.num_cpus is not None and args.num_cpus < 1):
        parser.error("--gpus-per-run and --max-retries must be >= 0, --num-cpus at least 1")
    problem = unwritable(args.out, folder=True)
    if problem:
        parser.error(f"--out: {problem}")
    try:
        rewards = [parse_reward(text) for text in args.rewards]
        runs = plan(args.tasks, rewards, args.seeds, overrides)
    except ValueError as exc:
        parser.error(str(exc))
    # Ray starts only if something is left to run (a finished grid's rerun just rebuilds the table).
    started = any(not finished(Path(args.out) / f"{run.name}.json", run) for run in runs) and start_ray(
        args.address, args.num_cpus)
    try:
        summary = run_grid(runs, args.out, gpus_per_run=args.gpus_per_run, max_retries=args.max_retries,
                           progress_every=args.progress_every)
    except GridInterrupted as stop:
        print(f"\ninterrupted: {stop.done} of {stop.total} runs are done and kept in {args.out}; resume with "
              f"the same command:\n  graphirl grid {shlex.join(argv)}", file=sys.stderr)
        raise SystemExit(130) from None
    finally:
        if started:
            import ray

            ray.shutdown()
    labels = [reward.label for reward in rewards]
    print(write_outputs(summary, args.out, args.tasks, labels))
    print(f"wrote {Path(args.out) / 'table.md'} and {Path(args.out) / 'curves.png'}; "
          f"{len(summary.finished)} runs trained, {len(summary.skipped)} skipped (done before), "
          f"{len(summary.failed)} failed")
    if summary.failed:
        print("failed runs:", file=sys.stderr)
        for name, error in summary.failed.items():
            print(f"  {name}: {error}", file=sys.stderr)
        raise SystemExit(1)



if __name__ == "__main__":
    main()
