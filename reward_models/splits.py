"""Held-out videos: which videos a training run holds out, and finding them again.

A run either splits its data (:func:`split_videos`: whole episodes, seeded) or takes
a separate folder of held-out videos, which must share no episode with the training
ones (:func:`check_disjoint`). The checkpoint records the held-out videos' names and
digests; :func:`heldout_videos` finds them again in a data folder for evaluation.
"""

from __future__ import annotations

from collections import Counter
from pathlib import PurePosixPath
from typing import Sequence

import numpy as np

from reward_models.data import BoxVideo, DataError, video_digest


def split_videos(videos: list[BoxVideo], fraction: float, rng: np.random.Generator, min_train: int):
    """(train, heldout): a seeded random ``fraction`` held out, at least 2 if any, leaving ``min_train``."""
    limit = len(videos) - min_train  # the training side keeps its batch
    count = int(round(fraction * len(videos)))
    if fraction > 0:
        count = min(max(count, 2), limit)
    # One episode's boxes from two sources (a generated set's boxes/ and truth/) go to
    # the same side, never one each: whole episodes are held out, in a seeded random
    # order, until ``count`` videos are (one episode more at most, within the limit).
    keys = [episode_key(v) for v in videos]
    sizes = Counter(keys)
    heldout_episodes: set[str] = set()
    held = 0
    for i in rng.permutation(len(videos)):
        if held >= count:
            break
        if keys[i] not in heldout_episodes and held + sizes[keys[i]] <= limit:
            heldout_episodes.add(keys[i])
            held += sizes[keys[i]]
    if held < 2:  # too few to score held-out pairs
        heldout_episodes = set()
    heldout = [v for v, k in zip(videos, keys) if k in heldout_episodes]
    train_videos = [v for v, k in zip(videos, keys) if k not in heldout_episodes]
    return train_videos, heldout


BOX_SOURCE_FOLDERS = ("boxes", "truth")


def episode_key(video: BoxVideo) -> str:
    """The video's name without its box-source folder: ``push/boxes/push_0001`` and
    ``push/truth/push_0001`` are one episode, ``gripper/0`` and ``longstick/0`` two."""
    return "/".join(p for p in PurePosixPath(video.name).parts if p not in BOX_SOURCE_FOLDERS)


def recorded_episode(video: BoxVideo) -> tuple | None:
    """Which generated episode a video records (task, env, seed, attempt), or None when
    its ``extra`` does not say: the ``boxes/`` and ``truth/`` copies of one episode
    (detector and simulator boxes) differ in every box but not in this."""
    extra = video.extra
    if "seed" not in extra or "attempt" not in extra:
        return None
    return video.source.task, extra.get("env_id"), extra["seed"], extra["attempt"]


def check_disjoint(train_videos: Sequence[BoxVideo], heldout: Sequence[BoxVideo], data: str, heldout_data: str) -> None:
    """Refuse held-out videos (from ``heldout_data``) that are also training videos (from
    ``data``): the same boxes, or the same generated episode with other boxes."""
    digests = {video_digest(v) for v in train_videos}
    episodes = {recorded_episode(v) for v in train_videos} - {None}
    shared = [v.name for v in heldout if video_digest(v) in digests or recorded_episode(v) in episodes]
    if shared:
        raise DataError(f"{heldout_data}: {len(shared)} held-out videos are also in the training data "
                        f"{data} (e.g. {shared[:3]}); held-out scores would be inflated")


def heldout_videos(checkpoint_meta: dict, videos: Sequence[BoxVideo], where: str) -> list[BoxVideo]:
    """The videos the checkpoint's training run held out, found by id among ``videos``."""
    data = checkpoint_meta.get("data") or {}
    if not isinstance(data, dict):
        raise DataError(f"{where}: the checkpoint's data record is a {type(data).__name__}, not a mapping; "
                        "use --split all")
    names, digests = data.get("heldout_videos") or [], data.get("heldout_digests")
    if not names:
        raise DataError(f"{where}: the checkpoint records no held-out videos; use --split all")
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise DataError(f"{where}: the checkpoint's data.heldout_videos is not a list of video names "
                        f"({type(names).__name__}); use --split all")
    # One per held-out video; checkpoints without digests are matched by name only.
    if digests is not None and (not isinstance(digests, list) or len(digests) != len(names)):
        raise DataError(f"{where}: the checkpoint's data.heldout_digests does not give one digest per held-out "
                        f"video ({len(names)}); use --split all")
    by_name = {v.name: v for v in videos}
    missing = [n for n in names if n not in by_name]
    if missing:
        raise DataError(
            f"{where}: {len(missing)} of the checkpoint's {len(names)} held-out videos are not in this data "
            f"directory (first: {missing[0]!r}); point --data at the data they came from "
            f"({data.get('heldout_from')}) or use --split all"
        )
    found = [by_name[n] for n in names]
    if digests is not None:
        changed = [v.name for v, d in zip(found, digests) if video_digest(v) != d]
        if changed:
            # Generated sets reuse names: this may be another set, even the training one.
            raise DataError(
                f"{where}: {len(changed)} of the checkpoint's {len(names)} held-out videos have other boxes in this "
                f"data directory than in training (first: {changed[0]!r}); point --data at the data they came "
                f"from ({data.get('heldout_from')}) or use --split all"
            )
    return found
