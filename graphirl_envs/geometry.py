"""Pure geometry: camera projection, 2-D boxes, overlap, drawing, path clearance,
round outlines.

Boxes are ``(x1, y1, x2, y2)`` in image coordinates normalised by the image width
and height, so ``(0, 0)`` is the top-left corner and ``(1, 1)`` the bottom-right.
"""

from __future__ import annotations

import functools
import itertools
import math
from typing import Sequence

import numpy as np


def focal_length_px(fovy_deg: float, height: int) -> float:
    """Focal length in pixels of a pinhole camera with vertical field of view ``fovy``."""
    return 0.5 * height / math.tan(math.radians(fovy_deg) / 2.0)


@functools.lru_cache(maxsize=None)
def sphere_cover(subdivisions: int = 2) -> np.ndarray:
    """Vertices of a geodesic polyhedron that contains the unit sphere: an icosahedron
    whose faces are split in four ``subdivisions`` times, its vertices on the sphere,
    then pushed out until its flattest face touches the sphere (any direction from
    the centre meets a face at least that far out, so the hull holds the sphere).
    Twice split: 162 points, under 2% beyond the sphere anywhere (cached, read-only)."""
    phi = (1.0 + math.sqrt(5.0)) / 2.0
    corners = [(0, a, b * phi) for a in (-1, 1) for b in (-1, 1)]
    vertices = [np.roll(c, k) for c in corners for k in range(3)]
    vertices = [v / np.linalg.norm(v) for v in np.array(vertices, dtype=float)]
    # The icosahedron's faces: triples of vertices that are pairwise neighbours.
    edge = min(np.linalg.norm(a - b) for a, b in itertools.combinations(vertices, 2))
    near = {(i, j) for i, j in itertools.combinations(range(12), 2)
            if np.linalg.norm(vertices[i] - vertices[j]) < edge * 1.01}
    faces = [f for f in itertools.combinations(range(12), 3)
             if all(pair in near for pair in itertools.combinations(f, 2))]
    for _ in range(subdivisions):
        midpoints: dict[tuple[int, int], int] = {}

        def midpoint(i: int, j: int) -> int:
            key = (min(i, j), max(i, j))
            if key not in midpoints:
                m = vertices[i] + vertices[j]
                vertices.append(m / np.linalg.norm(m))
                midpoints[key] = len(vertices) - 1
            return midpoints[key]

        split = []
        for a, b, c in faces:
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            split += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = split
    points = np.array(vertices)
    normals = np.cross(points[[f[1] for f in faces]] - points[[f[0] for f in faces]],
                       points[[f[2] for f in faces]] - points[[f[0] for f in faces]])
    plane_distances = np.abs(np.einsum("ij,ij->i", normals, points[[f[0] for f in faces]]))
    plane_distances /= np.linalg.norm(normals, axis=1)
    cover = points / plane_distances.min()
    cover.flags.writeable = False  # one cached array for every caller
    return cover


def segment_point_distance(start: np.ndarray, end: np.ndarray, point: np.ndarray) -> float:
    """Shortest distance from ``point`` to the segment from ``start`` to ``end``."""
    start, end, point = (np.asarray(v, dtype=float) for v in (start, end, point))
    span = end - start
    length_sq = float(span @ span)
    t = 0.0 if length_sq == 0.0 else min(1.0, max(0.0, float((point - start) @ span) / length_sq))
    return float(np.linalg.norm(start + t * span - point))


def project_points(
    points: np.ndarray, cam_pos: np.ndarray, cam_rot: np.ndarray, fovy_deg: float, width: int, height: int
) -> tuple[np.ndarray, np.ndarray]:
    """Project world points through a MuJoCo-convention camera.

    MuJoCo cameras look along their local -z axis with +x to the right and +y up;
    ``cam_rot`` holds the camera axes as columns (``data.cam_xmat`` reshaped to 3x3).
    Square pixels, principal point at the image centre.

    Returns ``(uv, depth)``: ``uv`` (P, 2) normalised image coordinates and ``depth``
    (P,) distance in front of the camera (non-positive means behind it).
    """
    local = (points - cam_pos) @ cam_rot
    depth = -local[:, 2]
    f = focal_length_px(fovy_deg, height)
    scale = np.array([f / width, -f / height])
    uv = local[:, :2] * (scale / np.maximum(depth, 1e-6)[:, None]) + 0.5
    return uv, depth


class FixedCameraProjector:
    """Projects outline points of rigid geoms through a camera fixed in the world.

    Everything that does not change between calls (the points in their geom's frame,
    the camera pose and intrinsics) is folded into one linear map of the geoms'
    poses, so projecting every point of a scene is a single matrix product. Each
    point ``l`` of geom ``g`` lands at ``x_g + R_g l`` in the world; in camera
    coordinates that is affine in ``(R_g, x_g)``, and so are the numerators and the
    denominator of the pinhole projection.

    ``outlines[i]`` holds geom i's points (K_i, 3) in its own frame. Calling the
    projector with the geoms' world rotations (G, 9, row-major, as
    ``data.geom_xmat``) and positions (G, 3) returns ``(uv, depth)`` like
    :func:`project_points`, points in ``outlines`` order.
    """

    def __init__(self, outlines: Sequence[np.ndarray], cam_pos: np.ndarray, cam_rot: np.ndarray, fovy_deg: float):
        f = focal_length_px(fovy_deg, 1)  # normalised image: width = height = 1
        # Rows of the camera frame giving (u * depth, v * depth, depth), u, v in [0, 1].
        x_axis, y_axis, z_axis = cam_rot.T
        to_image = np.stack([f * x_axis - 0.5 * z_axis, -f * y_axis - 0.5 * z_axis, -z_axis])
        n_geoms = len(outlines)
        total = sum(len(o) for o in outlines)
        linear = np.zeros((total, 3, 12 * n_geoms))
        row = 0
        for g, points in enumerate(outlines):
            for point in points:
                # world = R l + x, with R flattened row-major: world_i = sum_k R[3i+k] l_k + x_i
                world_map = np.zeros((3, 12))
                for i in range(3):
                    world_map[i, 3 * i : 3 * i + 3] = point
                    world_map[i, 9 + i] = 1.0
                block = to_image @ world_map
                linear[row, :, 9 * g : 9 * g + 9] = block[:, :9]
                linear[row, :, 9 * n_geoms + 3 * g : 9 * n_geoms + 3 * g + 3] = block[:, 9:]
                row += 1
        self._linear = linear.reshape(3 * total, 12 * n_geoms)
        self._offset = np.tile(-(to_image @ cam_pos), total)

    @classmethod
    def stacked(cls, projectors: Sequence[FixedCameraProjector]) -> FixedCameraProjector:
        """One projector for the same geoms seen by several cameras: its points are the
        first camera's, then the next one's, from one matrix product."""
        joined = cls.__new__(cls)
        joined._linear = np.concatenate([p._linear for p in projectors])
        joined._offset = np.concatenate([p._offset for p in projectors])
        return joined

    def __call__(self, geom_xmat: np.ndarray, geom_xpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pose = np.concatenate((geom_xmat.ravel(), geom_xpos.ravel()))
        image = (self._linear @ pose + self._offset).reshape(-1, 3)
        depth = image[:, 2]
        return image[:, :2] / np.maximum(depth, 1e-6)[:, None], depth


def boxes_from_points(uv: np.ndarray, depth: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box of each group of projected points, clipped to the image.

    Node i owns the points from ``starts[i]`` up to the next start (or the end). A
    node is visible when all of its points are in front of the camera and its clipped
    box has positive area; invisible nodes keep their clipped (possibly degenerate)
    box and are flagged ``False``.
    """
    boxes = np.concatenate((np.minimum.reduceat(uv, starts), np.maximum.reduceat(uv, starts)), axis=1)
    clipped, visible = clip_boxes(boxes)
    return clipped, visible & (np.minimum.reduceat(depth, starts) > 0.0)


def clip_boxes(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clip normalised boxes to the image; a box with no area left is not visible."""
    clipped = np.minimum(np.maximum(boxes, 0.0), 1.0)
    visible = (clipped[..., 2:] > clipped[..., :2]).all(axis=-1)
    return clipped, visible


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union of boxes ``a`` and ``b`` (broadcasting over leading dims)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ix = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0.0, None)
    iy = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0.0, None)
    inter = ix * iy
    area_a = (a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
    area_b = (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
    union = area_a + area_b - inter
    return np.where(union > 0.0, inter / np.where(union > 0.0, union, 1.0), 0.0)


def mask_to_box(mask: np.ndarray) -> np.ndarray | None:
    """Normalised box of the ``True`` pixels of an (H, W) mask, or ``None`` if empty.

    Pixel ``(r, c)`` covers ``[c, c+1) x [r, r+1)``, matching :func:`project_points`.
    """
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return None
    h, w = mask.shape
    return np.array([cols[0] / w, rows[0] / h, (cols[-1] + 1) / w, (rows[-1] + 1) / h])


def draw_boxes(
    image: np.ndarray,
    boxes: np.ndarray,
    labels: Sequence[str],
    visible: np.ndarray | None = None,
    thickness: int = 1,
) -> np.ndarray:
    """Return a copy of an RGB uint8 image with labelled boxes drawn on it."""
    import cv2

    out = np.ascontiguousarray(image).copy()
    h, w = out.shape[:2]
    palette = [(255, 64, 64), (64, 255, 64), (64, 160, 255), (255, 220, 0), (255, 0, 255), (0, 255, 255)]
    font_scale = max(0.3, h / 600.0)
    for i, (box, label) in enumerate(zip(boxes, labels)):
        if visible is not None and not visible[i]:
            continue
        colour = palette[i % len(palette)]
        p1 = (int(round(box[0] * w)), int(round(box[1] * h)))
        p2 = (int(round(box[2] * w)) - 1, int(round(box[3] * h)) - 1)
        cv2.rectangle(out, p1, p2, colour, thickness, lineType=cv2.LINE_AA)
        cv2.putText(
            out, label, (p1[0], max(p1[1] - 3, 8)), cv2.FONT_HERSHEY_SIMPLEX, font_scale, colour, 1, cv2.LINE_AA
        )
    return out
