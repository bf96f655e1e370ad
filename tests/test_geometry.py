"""Pure box geometry: projection, boxes, overlap."""

import numpy as np
import pytest

from graphirl_envs.geometry import (
    FixedCameraProjector,
    box_iou,
    boxes_from_points,
    clip_boxes,
    mask_to_box,
    project_points,
    segment_point_distance,
    sphere_cover,
)


def random_rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def test_point_on_the_optical_axis_projects_to_the_centre():
    cam_rot = np.eye(3)  # looks along -z
    uv, depth = project_points(np.array([[0.0, 0.0, -2.0]]), np.zeros(3), cam_rot, 60.0, 84, 84)
    np.testing.assert_allclose(uv, [[0.5, 0.5]])
    assert depth[0] == pytest.approx(2.0)


def test_projection_is_up_and_right_in_image_convention():
    # Half the vertical field of view up and to the right lands at the top-right corner.
    cam_rot = np.eye(3)
    t = np.tan(np.radians(30.0))
    uv, _ = project_points(np.array([[t, t, -1.0]]), np.zeros(3), cam_rot, 60.0, 100, 100)
    np.testing.assert_allclose(uv, [[1.0, 0.0]], atol=1e-12)


def test_fixed_camera_projector_matches_direct_projection():
    rng = np.random.default_rng(0)
    outlines = [rng.normal(size=(8, 3)) * 0.05, rng.normal(size=(32, 3)) * 0.05]
    cam_pos, cam_rot = np.array([2.0, 0.3, 1.4]), random_rotation(rng)
    projector = FixedCameraProjector(outlines, cam_pos, cam_rot, 50.0)
    for _ in range(5):
        xmat = np.stack([random_rotation(rng).ravel() for _ in outlines])
        xpos = rng.normal(size=(2, 3))
        world = np.concatenate([p + o @ m.reshape(3, 3).T for o, m, p in zip(outlines, xmat, xpos)])
        expected_uv, expected_depth = project_points(world, cam_pos, cam_rot, 50.0, 1, 1)
        uv, depth = projector(xmat, xpos)
        np.testing.assert_allclose(depth, expected_depth, atol=1e-12)
        front = expected_depth > 1e-6
        np.testing.assert_allclose(uv[front], expected_uv[front], atol=1e-9)


def test_boxes_from_points_groups_clips_and_flags():
    uv = np.array([[0.1, 0.2], [0.3, 0.4], [1.2, 1.3], [1.5, 1.6], [0.5, 0.5], [0.6, 0.7]])
    depth = np.array([1.0, 1.0, 1.0, 1.0, -1.0, 1.0])
    boxes, visible = boxes_from_points(uv, depth, np.array([0, 2, 4]))
    np.testing.assert_allclose(boxes[0], [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(boxes[1], [1.0, 1.0, 1.0, 1.0])  # off the image: clipped, flat
    assert visible.tolist() == [True, False, False]  # last: a point behind the camera


def test_clip_boxes():
    clipped, visible = clip_boxes(np.array([[-0.5, 0.2, 0.5, 1.5], [0.2, 0.2, 0.2, 0.6]]))
    np.testing.assert_allclose(clipped[0], [0.0, 0.2, 0.5, 1.0])
    assert visible.tolist() == [True, False]


def test_box_iou():
    a = np.array([0.0, 0.0, 0.5, 0.5])
    assert box_iou(a, a) == pytest.approx(1.0)
    assert box_iou(a, np.array([0.25, 0.0, 0.75, 0.5])) == pytest.approx(1 / 3)
    assert box_iou(a, np.array([0.6, 0.6, 0.9, 0.9])) == 0.0
    np.testing.assert_allclose(box_iou(np.stack([a, a]), a), [1.0, 1.0])


def test_sphere_cover_holds_the_sphere_and_hugs_it():
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(100_000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    for subdivisions, slack in ((0, 0.26), (1, 0.075), (2, 0.02)):
        support = (directions @ sphere_cover(subdivisions).T).max(axis=1)  # extent of the hull along each direction
        assert support.min() >= 1.0 - 1e-12, "the hull holds the whole unit sphere"
        assert support.max() <= 1.0 + slack
    assert sphere_cover().shape == (162, 3) and not sphere_cover().flags.writeable


def test_round_geom_outlines_cover_the_geom():
    import mujoco

    from graphirl_envs.mujoco_boxes import geom_outline_points

    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><geom type="sphere" size="0.05"/><geom type="capsule" size="0.02 0.06"/>'
        '<geom type="cylinder" size="0.03 0.04"/></worldbody></mujoco>')
    rng = np.random.default_rng(1)
    u = rng.normal(size=(20_000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    true_support = [  # the geom's own extent along each direction
        np.full(len(u), 0.05),
        0.02 + 0.06 * np.abs(u[:, 2]),
        0.03 * np.linalg.norm(u[:, :2], axis=1) + 0.04 * np.abs(u[:, 2]),
    ]
    for geom, truth in enumerate(true_support):
        support = (u @ geom_outline_points(model, geom).T).max(axis=1)
        ratio = support / truth
        assert ratio.min() >= 1.0 - 1e-9 and ratio.max() <= 1.03, (geom, ratio.min(), ratio.max())


def test_segment_point_distance():
    start, end = np.array([0.0, 0.0]), np.array([2.0, 0.0])
    assert segment_point_distance(start, end, [1.0, 0.5]) == pytest.approx(0.5)  # beside the middle
    assert segment_point_distance(start, end, [3.0, 0.0]) == pytest.approx(1.0)  # past the end
    assert segment_point_distance(start, end, [-3.0, 4.0]) == pytest.approx(5.0)  # before the start
    assert segment_point_distance(start, start, [3.0, 4.0]) == pytest.approx(5.0)  # a point, not a segment


def test_mask_to_box_pixel_convention():
    mask = np.zeros((10, 20), dtype=bool)
    mask[2:5, 4:10] = True
    np.testing.assert_allclose(mask_to_box(mask), [4 / 20, 2 / 10, 10 / 20, 5 / 10])
    assert mask_to_box(np.zeros((4, 4), dtype=bool)) is None
