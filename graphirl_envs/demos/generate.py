"""Generate demonstration data sets in the ``reward_models`` box format.

    graphirl-demos hand --task push --videos 198 --out data/demos
    graphirl-demos sweep --embodiment Gripper --variant Standard --episodes 1000 --out data/demos
    graphirl-demos all --out data/demos            # every task at the paper's sizes

xArm tasks (``hand``): a simulated hand, not the xArm, does the task in a scene whose
look is drawn per video; the third-person frames are written as an mp4 and the boxes
come from running the detector on those frames (PegInBox: and on the frames of the
side camera, its graph's second view, as the env's). The simulator's true boxes are stored
beside them (``truth/``) only to score the detector. Layout per task::

    <out>/<task>/boxes/<id>.npz      detector boxes: the training set
    <out>/<task>/truth/<id>.npz      simulator boxes of the same videos
    <out>/<task>/videos/<id>.mp4     the frames the detector saw
    <out>/<task>/failures/...        the same for failed episodes (evaluation only)
    <out>/<task>/manifest.json       settings, counts, detector accuracy, timing

SweepToTop (``sweep``): the env's scripted expert, boxes from the simulator, one
directory per variant and embodiment (``<out>/sweep/<Variant>/<Embodiment>/boxes``,
so ``graphirl-train-reward --data <out>/sweep/Standard --exclude-embodiments gripper``
trains on the other three embodiments).

Every video is drawn from ``(seed, attempt index)`` alone, attempts are consumed in
order and the first successes are kept, so a data set is the same for any number of
workers.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import multiprocessing
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from graphirl_envs.demos.tracking import TASK_NODE_ROLES, detections_to_nodes
from reward_models.cli_args import add_renamed_option
from graphirl_envs.video import write_mp4

PAPER_SIZES = {"reach": 256, "push": 198, "peg_in_box": 162}
SWEEP_EPISODES = 1000  # per embodiment and variant in the paper
FPS = 25.0  # the xArm envs' control rate
HAND_DOMAIN = "hand-randomised"


@dataclass
class HandDemoSettings:
    """How human-like demonstrations are varied (one draw per video)."""

    frame_size: int = 224  # rendered third-person frame, square
    speed: tuple[float, float] = (0.2, 0.55)  # fraction of the expert's (robot) speed
    start_pause: tuple[int, int] = (5, 30)  # frames the hand waits before moving
    end_hold: tuple[int, int] = (8, 30)  # frames kept after the task is done, from the first to below the second
    # Push: done means the cube is this close to the goal (metres), not just inside the
    # 10 cm success radius: the last frames are what a learned reward takes as the goal,
    # and a goal 4 to 10 cm short taught SAC to stop short. Not the expert's own 4 cm
    # stop: the jittery hand, slowed near the goal, often dithered to max_frames before
    # it. 0.10 is the success radius.
    push_home: float = 0.06
    jitter: float = 0.05  # std of the smooth (Ornstein-Uhlenbeck) action noise
    max_frames: int = 300  # 12 s at 25 fps (the paper's videos: 1.7 to 11.7 s)
    max_gap: int = 5  # detection gaps up to this many frames are interpolated


@dataclass
class HandEpisode:
    frames: list[np.ndarray]
    detected_boxes: np.ndarray
    detected_mask: np.ndarray
    true_boxes: np.ndarray
    true_visible: np.ndarray
    success: bool
    extra: dict = field(default_factory=dict)
    actions: np.ndarray | None = None  # the hand's action before each step; not saved


def episode_rng(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, index]))


def record_hand_episode(task: str, seed: int, index: int, settings: HandDemoSettings,
                        perturbed: bool = False) -> HandEpisode:
    """Simulate, render and detect (:class:`ColourDetector`) one hand demonstration.

    ``perturbed`` makes a deliberately failing episode for evaluation sets: the hand
    wanders with heavy noise and gives up part way.
    """
    from graphirl_envs.demos.appearance import sample_appearance
    from graphirl_envs.demos.detector import ColourDetector
    from graphirl_envs.demos.hand_scene import HandScene
    from graphirl_envs.xarm.expert import PegInBoxExpert, PushExpert, ReachExpert

    home = settings.push_home if task == "push" else None
    if home is not None:
        check_push_home(home)
    rng = episode_rng(seed, index)
    look = sample_appearance(task, rng)
    scene = HandScene(task, look, settings.frame_size)
    detector = ColourDetector()
    try:
        scene.reset(rng)
        expert = {"reach": ReachExpert, "push": PushExpert, "peg_in_box": PegInBoxExpert}[task](scene)
        if isinstance(expert, PushExpert):
            expert.steer_within = 1.0  # a hand pushes with its whole width
            # The shipped push rewards were trained on hands that sometimes clip the
            # cube on their way behind it; keeping that keeps them rebuildable.
            expert.clear_paths = False
        speed = rng.uniform(*settings.speed)
        pause = int(rng.integers(*settings.start_pause))
        hold = int(rng.integers(*settings.end_hold))
        give_up = int(rng.integers(15, 40)) if perturbed else settings.max_frames
        noise = np.zeros(scene.action_axes)
        frames, true_boxes, true_visible, actions = [], [], [], []
        detections = {camera: [] for camera in scene.cameras}  # per view of the graph
        done_for = 0
        for t in range(settings.max_frames):
            for camera, found in detections.items():
                frame = scene.render(camera)
                if camera == scene.cameras[0]:  # the video written is the first view's
                    frames.append(frame)
                found.append(detector(frame))
            boxes, visible = scene.node_boxes()
            true_boxes.append(boxes)
            true_visible.append(visible)
            finished = scene.is_success() if home is None else scene.goal_distance() < home
            done_for = done_for + 1 if finished else 0
            if done_for > hold or (perturbed and t >= give_up):
                break
            noise = 0.8 * noise + rng.normal(0.0, settings.jitter * (6.0 if perturbed else 1.0), scene.action_axes)
            if t < pause or t >= give_up:
                action = np.zeros(scene.action_axes)
            elif perturbed:
                action = 0.5 * speed * expert.act() + noise + rng.normal(0.0, 0.5, scene.action_axes)
            else:
                action = speed * expert.act() + noise
            actions.append(np.clip(action, -1.0, 1.0))
            scene.step(actions[-1])
        success = scene.is_success()
        goal_distance = scene.goal_distance()
    finally:
        scene.close()
    # Each view's nodes are tracked in its own video; the graph lists them view by view.
    # The scene knows its objects' colours, so they name the object nodes' tracks: by
    # motion alone, an attempt in which the cube never moves has two still objects.
    labels = {node: f"{colour} object" for node, colour in object_colours(task, look).items()}
    views = [detections_to_nodes(found, TASK_NODE_ROLES[task], labels, max_gap=settings.max_gap)
             for found in detections.values()]
    boxes, mask = (np.concatenate(parts, axis=1) for parts in zip(*views))
    extra = {
        "seed": seed,
        "attempt": index,
        "frames": len(frames),
        "speed": float(speed),
        "goal_distance": round(goal_distance, 4),  # metres, at the last frame
        "perturbed": perturbed,
        "appearance": look.to_json(),
    }
    return HandEpisode(frames, boxes, mask, np.array(true_boxes), np.array(true_visible), bool(success), extra,
                       np.array(actions).reshape(-1, scene.action_axes))


def detection_accuracy(episodes_boxes, episodes_mask, episodes_truth, episodes_visible, node_names) -> dict:
    """Mean IoU of detected against true boxes (frames where the node is in view), per
    node and overall, and the fraction of frames in which every node was found."""
    from graphirl_envs.geometry import box_iou

    ious = {name: [] for name in node_names}
    all_found = []
    for boxes, mask, truth, visible in zip(episodes_boxes, episodes_mask, episodes_truth, episodes_visible):
        iou = np.where(mask, box_iou(boxes, truth), 0.0)
        for n, name in enumerate(node_names):
            ious[name].extend(iou[visible[:, n], n].tolist())
        all_found.extend(mask.all(axis=1).tolist())
    per_node = {name: float(np.mean(v)) if v else float("nan") for name, v in ious.items()}
    pooled = [x for v in ious.values() for x in v]
    return {"mean_iou": float(np.mean(pooled)), "per_node_iou": per_node, "frames_all_found": float(np.mean(all_found))}


def _hand_attempt(args) -> tuple[int, HandEpisode | None]:
    """One attempt; None when the detector could not follow the video (a node seen too
    rarely to track), which is left out as a real video would be."""
    from graphirl_envs.demos.tracking import TrackingError

    task, seed, index, settings, perturbed = args
    try:
        return index, record_hand_episode(task, seed, index, settings, perturbed=perturbed)
    except TrackingError:
        return index, None


# The detector loses a node in a few attempts in a hundred at the default frame size;
# this many in a row means it cannot work at all (frames too small, say).
MAX_UNTRACKED_IN_A_ROW = 30


class UntrackableError(RuntimeError):
    """The detector cannot follow the videos at these settings."""


def _tracked(attempts, task: str, settings: HandDemoSettings):
    """``attempts`` without those the detector could not follow, stopping with an error
    once too many in a row fail, which would otherwise go on for ever."""
    in_a_row = 0
    for index, episode in attempts:
        in_a_row = in_a_row + 1 if episode is None else 0
        if in_a_row >= MAX_UNTRACKED_IN_A_ROW:
            raise UntrackableError(f"{task}: the detector could not follow {in_a_row} attempts in a row at "
                                   f"{settings.frame_size}x{settings.frame_size} pixels; use larger frames "
                                   f"(--frame-size, HandDemoSettings.frame_size)")
        yield index, episode


def _attempts(task: str, seed: int, first: int, settings: HandDemoSettings, perturbed: bool, workers: int):
    """Episodes for attempt indices ``first, first + 1, ...`` in order, for as long as
    the caller keeps asking (work is handed out a few attempts ahead)."""
    jobs = ((task, seed, i, settings, perturbed) for i in range(first, first + 10**9))
    if workers <= 1:
        yield from map(_hand_attempt, jobs)
        return
    # forkserver: workers never inherit a GL context from this process.
    with multiprocessing.get_context("forkserver").Pool(workers) as pool:
        yield from pool.imap(_hand_attempt, jobs, chunksize=1)


def generate_hand_dataset(task: str, out: Path, videos: int, seed: int = 0, failures: int = 0,
                          settings: HandDemoSettings | None = None, workers: int = 1, progress: bool = True,
                          write_videos: bool = True, overwrite: bool = False) -> dict:
    """Write ``videos`` successful hand demonstrations of ``task`` (and ``failures``
    failed ones) under ``out/<task>``; return the manifest. ``overwrite`` replaces
    an earlier set there (by default one is refused).

    Failures are the expert's own failed attempts met on the way, topped up with
    perturbed attempts (their own index range, so they never change the successes).
    """
    from tqdm import tqdm

    from graphirl_envs.demos.detector import ColourDetector
    from graphirl_envs.demos.hand_scene import graph_node_names
    from reward_models.data import BoxVideo, Source, save_video

    if task not in PAPER_SIZES:
        raise ValueError(f"unknown task {task!r}; expected one of {tuple(PAPER_SIZES)}")
    _check_counts(videos, failures)
    settings = settings or HandDemoSettings()
    check_push_home(settings.push_home)
    with _staged_set_folder(Path(out) / task, overwrite) as root:
        node_names = graph_node_names(task)
        start = time.perf_counter()
        kept = {"success": [], "failure": []}
        attempts = untracked = 0

        def save(episode: HandEpisode, index: int) -> None:
            kind = "success" if episode.success else "failure"
            folder = root if episode.success else root / "failures"
            name = f"{task}_{index:07d}"
            extra = dict(episode.extra, video=f"videos/{name}.mp4" if write_videos else None)
            sources = (("boxes", episode.detected_boxes, episode.detected_mask, ColourDetector.name),
                       ("truth", episode.true_boxes, episode.true_visible, "sim-projection"))
            for sub, boxes, mask, detector in sources:
                source = Source(task=task, embodiment="hand", domain=HAND_DOMAIN, detector=detector)
                save_video(folder / sub / name, BoxVideo(boxes, mask, node_names, FPS, source, episode.success, extra))
            if write_videos:
                write_mp4(folder / "videos" / f"{name}.mp4", episode.frames, FPS, codec="mp4v")  # as the sets were
            episode.frames = []  # written: do not hold every video's frames in memory
            kept[kind].append(episode)

        with tqdm(total=videos, desc=f"{task} demos", disable=not progress, unit="video") as bar:
            for index, episode in _tracked(_attempts(task, seed, 0, settings, False, workers), task, settings):
                attempts += 1
                if episode is None:
                    untracked += 1
                elif episode.success:
                    save(episode, index)
                    bar.update(1)
                elif len(kept["failure"]) < failures:
                    save(episode, index)
                if len(kept["success"]) >= videos:
                    break
        if len(kept["failure"]) < failures:
            with tqdm(total=failures, initial=len(kept["failure"]), desc=f"{task} failures",
                      disable=not progress) as bar:
                for index, episode in _tracked(_attempts(task, seed, 10**7, settings, True, workers), task,
                                               settings):
                    attempts += 1
                    if episode is None:
                        untracked += 1
                    elif not episode.success:
                        save(episode, index)
                        bar.update(1)
                    if len(kept["failure"]) >= failures:
                        break

        successes = kept["success"]
        lengths = [e.extra["frames"] for e in successes]
        accuracy = detection_accuracy([e.detected_boxes for e in successes], [e.detected_mask for e in successes],
                                      [e.true_boxes for e in successes], [e.true_visible for e in successes],
                                      node_names)
        manifest = {
            "task": task,
            "embodiment": "hand",
            "domain": HAND_DOMAIN,
            "seed": seed,
            "videos": len(successes),
            "failures": len(kept["failure"]),
            "attempts": attempts,
            "untracked": untracked,  # attempts left out: the detector could not follow them
            "frames": {"total": int(sum(lengths)), "min": int(min(lengths)), "mean": float(np.mean(lengths)),
                       "max": int(max(lengths))},
            "settings": asdict(settings),
            "detector_accuracy": accuracy,
            "seconds": time.perf_counter() - start,
            "workers": workers,
        }
        (root / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
        return manifest


# ---------------------------------------------------------------------------- sweep
def record_sweep_episode(env, expert, seed: int, hold: int = 5):
    """One SweepToTop episode: boxes (T, N, 4), visible (T, N), final info."""
    obs, info = env.reset(seed=seed)
    expert.reset()
    boxes, visible = [info["boxes"]], [info["boxes_visible"]]
    done_for = 0
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(expert.act())
        boxes.append(info["boxes"])
        visible.append(info["boxes_visible"])
        done_for = done_for + 1 if info["is_success"] else 0
        if done_for > hold:
            break
    return np.array(boxes), np.array(visible), info


def generate_sweep_dataset(embodiment: str, variant: str, out: Path, episodes: int, seed: int = 0,
                           failures: int = 0, progress: bool = True, overwrite: bool = False) -> dict:
    """Successful (and optionally failed) SweepToTop episodes of one embodiment and
    variant, boxes from the simulator, under ``out/sweep/<Variant>/<Embodiment>``.
    ``overwrite`` replaces an earlier set there (by default one is refused)."""
    import gymnasium as gym
    from tqdm import tqdm

    from graphirl_envs import SWEEP_ID
    from graphirl_envs.sweep.expert import SweepToTopExpert
    from graphirl_envs.sweep.physics import STEP_SECONDS
    from reward_models.data import BoxVideo, Source, save_video

    _check_counts(episodes, failures)
    env_id = SWEEP_ID.format(embodiment=embodiment, variant=variant)
    with _staged_set_folder(Path(out) / "sweep" / variant / embodiment, overwrite) as root:
        env = gym.make(env_id, obs_mode="state")
        fps = 1.0 / STEP_SECONDS
        start = time.perf_counter()
        kept = {"success": 0, "failure": 0}
        attempt = 0
        bar = tqdm(total=episodes, desc=f"{embodiment}-{variant}", disable=not progress, unit="episode")
        while kept["success"] < episodes or kept["failure"] < failures:
            episode_seed = int(np.random.SeedSequence([seed, attempt]).generate_state(1)[0])
            noisy = kept["success"] >= episodes  # only failures still wanted: let a noisy expert fail
            expert = SweepToTopExpert.as_recorded(env, noise_scale=0.6 if noisy else 0.0, seed=episode_seed)
            boxes, visible, info = record_sweep_episode(env, expert, episode_seed)
            attempt += 1
            kind = "success" if info["is_success"] else "failure"
            wanted = episodes if kind == "success" else failures
            if kept[kind] >= wanted:
                continue
            folder = root if kind == "success" else root / "failures"
            source = Source(task="sweep_to_top", embodiment=embodiment.lower(), domain=variant.lower(),
                            detector="sim-boxes")
            extra = {"env_id": env_id, "seed": episode_seed, "attempt": attempt - 1,
                     "eval_score": float(info["eval_score"])}
            save_video(folder / "boxes" / f"{embodiment}-{variant}_{attempt - 1:05d}",
                       BoxVideo(boxes, visible, env.unwrapped.node_names, fps, source, kind == "success", extra))
            kept[kind] += 1
            if kind == "success":
                bar.update(1)
        bar.close()
        env.close()
        manifest = {"env_id": env_id, "seed": seed, "episodes": kept["success"], "failures": kept["failure"],
                    "attempts": attempt, "seconds": time.perf_counter() - start}
        (root / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
        return manifest


def object_colours(task: str, look) -> dict[str, str]:
    """The palette colour of each object node of ``task`` in a scene of ``look``."""
    fields = {"reach": {"goal": "goal_colour"}, "push": {"cube": "object_colour", "goal": "goal_colour"},
              "peg_in_box": {"peg": "peg_colour", "box": "box_colour"}}[task]
    return {node: getattr(look, field) for node, field in fields.items()}


def _check_counts(successes: int, failures: int) -> None:
    if not isinstance(successes, (int, np.integer)) or successes < 1:
        raise ValueError(f"a data set needs at least 1 successful episode, got {successes!r}")
    if not isinstance(failures, (int, np.integer)) or failures < 0:
        raise ValueError(f"failures must be 0 or more, got {failures!r}")


def check_push_home(push_home: float) -> None:
    # Beyond the success radius no video would end a success: attempts without end.
    from graphirl_envs.demos.hand_scene import SUCCESS_THRESHOLD

    if not 0.0 < push_home <= SUCCESS_THRESHOLD["push"]:
        raise ValueError(f"push_home must be in (0, {SUCCESS_THRESHOLD['push']}] m, got {push_home}")


def _check_set_folder(root: Path, overwrite: bool) -> None:
    """A set goes into an empty folder: the files of an earlier, different run left
    beside a new one would be loaded as part of it."""
    if root.exists() and any(root.iterdir()) and not overwrite:
        raise FileExistsError(f"{root} already holds a data set; pass --overwrite (overwrite=True) to "
                              "replace it, or choose another --out")


def _staging_folder(root: Path) -> Path:
    return root.with_name(f".{root.name}.incomplete")


def _check_no_staging(root: Path) -> None:
    staging = _staging_folder(root)
    if staging.exists() or staging.is_symlink():
        raise FileExistsError(f"{staging} exists: another run is writing this set, or one was killed; "
                              "delete that folder if none is running")


@contextlib.contextmanager
def _staged_set_folder(root: Path, overwrite: bool):
    """The folder to write a set into: a hidden one beside ``root``, moved into place,
    manifest and all, only once the set is complete. An interrupted run so leaves no
    partial set that the reward rebuild or training would take for a whole one (data
    sets skip hidden folders), an earlier set is replaced only by a finished one, and a
    second run started on the same set meanwhile is refused."""
    _check_set_folder(root, overwrite)
    staging = _staging_folder(root)
    root.parent.mkdir(parents=True, exist_ok=True)
    try:
        staging.mkdir()
    except FileExistsError:
        _check_no_staging(root)
        raise
    replaced = root.with_name(f".{root.name}.replaced")
    try:
        yield staging
        _check_set_folder(root, overwrite)  # again: another run may have finished one meanwhile
        shutil.rmtree(replaced, ignore_errors=True)  # a killed run's
        if root.exists():
            root.rename(replaced)  # out of the way whole, so the old set is never half deleted
        try:
            staging.rename(root)
        except BaseException:
            if replaced.exists() and not root.exists():
                replaced.rename(root)  # the old set back
            raise
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    shutil.rmtree(replaced, ignore_errors=True)


# ------------------------------------------------------------------------------ CLI
def main(argv: list[str] | None = None) -> None:
    from graphirl_envs import SWEEP_EMBODIMENTS, SWEEP_VARIANTS

    parser = argparse.ArgumentParser(prog="graphirl-demos", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    hand = sub.add_parser("hand", help="hand demonstrations of an xArm task")
    hand.add_argument("--task", required=True, choices=sorted(PAPER_SIZES))
    hand.add_argument("--videos", type=int, default=None, help="successful videos (default: the paper's size)")
    sweep = sub.add_parser("sweep", help="SweepToTop demonstrations")
    sweep.add_argument("--embodiment", required=True, choices=SWEEP_EMBODIMENTS)
    sweep.add_argument("--variant", required=True, choices=SWEEP_VARIANTS)
    sweep.add_argument("--episodes", type=int, default=SWEEP_EPISODES)
    every = sub.add_parser("all", help="every task: xArm hand sets at the paper's sizes, all SweepToTop sets")
    every.add_argument("--scale", type=float, default=1.0, help="multiply every set's size (e.g. 0.1 for a quick run)")
    for p in (hand, sweep, every):
        p.add_argument("--out", type=Path, default=Path("data/demos"))
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--failures", type=int, default=0, help="failed episodes to write for evaluation")
        p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True, help="show progress bars")
        add_renamed_option(p, "--quiet", "--no-progress", "progress", flag_value=False)
        p.add_argument("--overwrite", action="store_true", help="replace sets already under --out")
    for p in (hand, every):
        p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
        p.add_argument("--frame-size", type=int, default=HandDemoSettings.frame_size)
        p.add_argument("--push-home", type=float, default=HandDemoSettings.push_home, metavar="METRES",
                       help="a push video ends once the cube is this close to the goal (and held there)")
        p.add_argument("--no-videos", action="store_true", help="do not keep the mp4 files")
    args = parser.parse_args(argv)
    progress = args.progress
    # Checked before anything is written: a bad value must not stop a long run half-way.
    count = getattr(args, "videos", None) if args.command == "hand" else getattr(args, "episodes", None)
    if count is not None and count < 1:
        parser.error(f"a data set needs at least 1 successful episode, got {count}")
    if args.failures < 0:
        parser.error(f"--failures must be 0 or more, got {args.failures}")
    if not 0 < getattr(args, "scale", 1.0) < math.inf:  # False for NaN as well
        parser.error(f"--scale must be a positive finite number, got {args.scale}")
    if args.seed < 0:
        parser.error(f"--seed must be 0 or more, got {args.seed}")
    size = getattr(args, "frame_size", None)
    if size is not None and (size < 32 or size % 2):
        # Even: the mp4 encoder needs it, and would crop an odd frame the detector saw whole.
        # Below 32 the detector loses the objects in nearly every video.
        parser.error(f"--frame-size must be an even number of pixels, at least 32, got {size}")
    workers = getattr(args, "workers", 1)
    if not 1 <= workers <= (os.cpu_count() or 1):
        parser.error(f"--workers must be from 1 to this machine's {os.cpu_count() or 1} cores (more only costs "
                     f"memory), got {workers}")
    from reward_models.cli_args import unwritable

    problem = unwritable(args.out, folder=True)
    if problem:
        parser.error(f"--out: {problem}")
    if args.command != "sweep":
        try:
            check_push_home(args.push_home)
        except ValueError as exc:
            parser.error(f"--push-home: {exc}")
    # Every set's folder checked before the first is written: `all` must not stop on an
    # earlier set after hours of work.
    if args.command == "hand":
        folders = [args.out / args.task]
    else:
        sweep_sets = [(args.embodiment, args.variant)] if args.command == "sweep" else [
            (embodiment, variant) for embodiment in SWEEP_EMBODIMENTS for variant in SWEEP_VARIANTS]
        folders = [args.out / "sweep" / variant / embodiment for embodiment, variant in sweep_sets]
        if args.command == "all":
            folders += [args.out / task for task in PAPER_SIZES]
    try:
        for folder in folders:
            _check_set_folder(folder, args.overwrite)
            _check_no_staging(folder)
    except FileExistsError as exc:  # a set already there, or one being written
        parser.error(str(exc))
    try:
        _generate(args, progress)
    except (FileExistsError, UntrackableError) as exc:  # another run writing a set meanwhile; frames too small
        raise SystemExit(f"graphirl-demos: error: {exc}") from None


def _generate(args: argparse.Namespace, progress: bool) -> None:
    from graphirl_envs import SWEEP_EMBODIMENTS, SWEEP_VARIANTS

    if args.command == "sweep":
        print(json.dumps(generate_sweep_dataset(args.embodiment, args.variant, args.out, args.episodes, args.seed,
                                                args.failures, progress, args.overwrite), indent=2))
        return
    settings = HandDemoSettings(frame_size=args.frame_size, push_home=args.push_home)
    if args.command == "hand":
        count = PAPER_SIZES[args.task] if args.videos is None else args.videos
        tasks = {args.task: count}
    else:
        tasks = {task: max(1, round(size * args.scale)) for task, size in PAPER_SIZES.items()}
    for task, count in tasks.items():
        manifest = generate_hand_dataset(task, args.out, count, args.seed, args.failures, settings, args.workers,
                                         progress, write_videos=not args.no_videos, overwrite=args.overwrite)
        print(json.dumps({k: manifest[k] for k in ("task", "videos", "failures", "attempts", "seconds",
                                                  "detector_accuracy")}, indent=2))
    if args.command == "all":
        for embodiment in SWEEP_EMBODIMENTS:
            for variant in SWEEP_VARIANTS:
                episodes = max(1, round(SWEEP_EPISODES * args.scale))
                generate_sweep_dataset(embodiment, variant, args.out, episodes, args.seed, args.failures, progress,
                                       args.overwrite)


if __name__ == "__main__":
    main()
