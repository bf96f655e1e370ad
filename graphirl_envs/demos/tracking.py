"""From per-frame detections to graph-node box sequences.

1. Tracks: detections are linked over time by label and overlap (a frame with two
   detections of one label keeps the one overlapping the track's last box most,
   else the most confident one).
2. Nodes: each of the task's nodes takes one track, by an explicit label or by its
   role: ``"hand"`` (the track labelled ``hand``), ``"moving"`` (the object track
   that moves most: the pushed cube, the carried peg) or ``"static"`` (the one whose
   centre strays least: a goal marker, the box). Only object tracks seen in at least
   40% as many frames as the best-seen one take a role: a clutter blob seen now and
   then, at scattered places, out-moves a pushed cube across its gaps.
3. Gaps: a static node does not move, it is only hidden at times (the hand over the
   goal, the cube on it), and hiding only shrinks its box: every frame takes its
   unoccluded extent, the median of its boxes at least ``STATIC_FULL_AREA`` as large
   as the largest. Other nodes' gaps of at most ``max_gap`` frames are interpolated,
   longer ones are left out and marked in the mask.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from graphirl_envs.demos.detector import Detection
from graphirl_envs.geometry import box_iou

# The nodes of each xArm task and how to find them (same order as the envs' nodes).
TASK_NODE_ROLES: dict[str, dict[str, str]] = {
    "reach": {"gripper": "hand", "goal": "static"},
    "push": {"gripper": "hand", "cube": "moving", "goal": "static"},
    "peg_in_box": {"peg": "moving", "box": "static"},
}
ROLES = ("hand", "moving", "static")
MIN_TRACK_COVERAGE = 0.3  # a track seen in fewer frames than this is clutter
RELATIVE_TRACK_COVERAGE = 0.4  # ... or one seen in fewer than 40% as many frames as the best-seen object
STATIC_FULL_AREA = 0.8


class TrackingError(ValueError):
    """The detections cannot be turned into the task's nodes (the message says why)."""


@dataclass
class Track:
    label: str
    boxes: np.ndarray  # (T, 4)
    seen: np.ndarray  # (T,) bool

    @property
    def coverage(self) -> float:
        return float(self.seen.mean())

    def motion(self) -> float:
        """How far the box centre travels (sum of the moves between the frames that see it)."""
        centres = (self.boxes[self.seen, :2] + self.boxes[self.seen, 2:]) / 2.0
        return float(np.linalg.norm(np.diff(centres, axis=0), axis=1).sum()) if len(centres) > 1 else 0.0

    def spread(self) -> float:
        """How far the box centre strays from its mean over the frames that see it (a
        static node's only moves are detector jitter, however often it is seen)."""
        centres = (self.boxes[self.seen, :2] + self.boxes[self.seen, 2:]) / 2.0
        return float(np.linalg.norm(centres.std(axis=0))) if len(centres) else 0.0


def build_tracks(detections: Sequence[Sequence[Detection]]) -> dict[str, Track]:
    """One track per label over the video."""
    frames = len(detections)
    tracks: dict[str, Track] = {}
    for t, found in enumerate(detections):
        by_label: dict[str, list[Detection]] = {}
        for det in found:
            by_label.setdefault(det.label, []).append(det)
        for label, candidates in by_label.items():
            track = tracks.get(label)
            if track is None:
                track = tracks[label] = Track(label, np.zeros((frames, 4), np.float32), np.zeros(frames, bool))
            best = max(candidates, key=lambda d: d.score)
            if len(candidates) > 1 and track.seen[:t].any():
                last = track.boxes[np.flatnonzero(track.seen[:t])[-1]]
                best = max(candidates, key=lambda d: (float(box_iou(d.box, last)), d.score))
            track.boxes[t] = best.box
            track.seen[t] = True
    return tracks


def assign_nodes(
    tracks: Mapping[str, Track], roles: Mapping[str, str], labels: Mapping[str, str] | None = None
) -> dict[str, Track]:
    """Give each node a track: ``labels[node]`` if given, else by ``roles[node]``."""
    labels = dict(labels or {})
    unknown = set(labels) - set(roles)
    if unknown:
        raise TrackingError(f"label mapping names nodes {sorted(unknown)} that the task does not have {list(roles)}")
    shared = sorted(label for label, count in Counter(labels.values()).items() if count > 1)
    if shared:
        raise TrackingError(f"label mapping gives one detector label to several nodes: {shared} "
                            f"({ {n: l for n, l in labels.items() if l in shared} })")
    chosen: dict[str, Track] = {}
    for node, label in labels.items():
        if label not in tracks:
            raise TrackingError(f"node {node!r}: no detection labelled {label!r} (labels seen: {sorted(tracks)})")
        chosen[node] = tracks[label]
    used = {t.label for t in chosen.values()}
    candidates = [t for t in tracks.values() if t.label not in used and t.coverage >= MIN_TRACK_COVERAGE]
    for node, role in roles.items():
        if node in chosen:
            continue
        if role not in ROLES:
            raise TrackingError(f"node {node!r} has unknown role {role!r}; expected one of {ROLES}")
        if role == "hand":
            pool = [t for t in candidates if t.label == "hand"]
        else:
            pool = [t for t in candidates if t.label != "hand"]
        if not pool:
            owners = {t.label: name for name, t in chosen.items()}
            raise TrackingError(
                f"node {node!r} ({role}): no free {'hand' if role == 'hand' else 'object'} track seen in at least "
                f"{MIN_TRACK_COVERAGE:.0%} of the frames (tracks: "
                + ", ".join(f"{t.label} {t.coverage:.0%}" + (f", taken by node {owners[t.label]!r}"
                                                              if t.label in owners else "")
                            for t in tracks.values())
                + ")"
            )
        if role in ("moving", "static"):
            # A task object is in most of the video; a clutter blob seen now and then,
            # at scattered places, would out-move the pushed cube across its gaps.
            best = max(t.coverage for t in pool)
            pool = [t for t in pool if t.coverage >= RELATIVE_TRACK_COVERAGE * best]
        if role == "moving":
            pick = max(pool, key=Track.motion)
        elif role == "static":
            pick = min(pool, key=Track.spread)
        else:
            pick = pool[0]
        chosen[node] = pick
        candidates.remove(pick)
    return {node: chosen[node] for node in roles}


def fill_gaps(track: Track, static: bool, max_gap: int) -> tuple[np.ndarray, np.ndarray]:
    """Boxes (T, 4) and mask (T,) of one node, gaps filled as the module describes."""
    boxes = track.boxes.copy()
    seen = track.seen.copy()
    if not seen.any():
        return np.zeros_like(boxes), seen
    if static:
        observed = track.boxes[seen]
        area = (observed[:, 2] - observed[:, 0]) * (observed[:, 3] - observed[:, 1])
        full = observed[area >= STATIC_FULL_AREA * area.max()]
        boxes[:] = np.median(full, axis=0)
        return boxes, np.ones_like(seen)
    idx = np.flatnonzero(seen)
    for a, b in zip(idx[:-1], idx[1:]):
        if 1 < b - a <= max_gap + 1:
            weights = np.linspace(0.0, 1.0, b - a + 1)[1:-1, None]
            boxes[a + 1 : b] = (1 - weights) * boxes[a] + weights * boxes[b]
            seen[a + 1 : b] = True
    boxes[~seen] = 0.0
    return boxes, seen


def detections_to_nodes(
    detections: Sequence[Sequence[Detection]],
    roles: Mapping[str, str],
    labels: Mapping[str, str] | None = None,
    max_gap: int = 5,
) -> tuple[np.ndarray, np.ndarray]:
    """The whole pipeline: boxes float32 (T, N, 4) and mask bool (T, N) in ``roles`` order."""
    if not detections:
        raise TrackingError("the video has no frames")
    if not any(detections):
        raise TrackingError("no detections in any frame of the video")
    nodes = assign_nodes(build_tracks(detections), roles, labels)
    boxes, mask = [], []
    for node, track in nodes.items():
        b, m = fill_gaps(track, roles[node] == "static", max_gap)
        boxes.append(b)
        mask.append(m)
    return np.stack(boxes, axis=1).astype(np.float32), np.stack(mask, axis=1)
