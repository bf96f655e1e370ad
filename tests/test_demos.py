"""Demonstration domains, detector, tracking and video ingestion."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import cv2
import gymnasium as gym
import mujoco
import numpy as np
import pytest

import graphirl_envs
from graphirl_envs.demos.appearance import (CAMERA_POS, CAMERA_TARGET, OBJECT_COLOURS, SIDE_CAMERA_POS, SIDE_CAMERA_TARGET,
                                           sample_appearance)
from graphirl_envs.demos.detector import ColourDetector, Detection
from graphirl_envs.demos.generate import (HandDemoSettings, episode_rng, generate_hand_dataset, generate_sweep_dataset,
                                         record_hand_episode)
from graphirl_envs.demos.generate import main as generate_main
from graphirl_envs.demos.hand_scene import TASK_CAMERAS, HandScene, build_scene_xml, graph_node_names
from graphirl_envs.demos.ingest import IngestError, ingest, ingest_video, input_name, read_frames
from graphirl_envs.demos.tracking import (TASK_NODE_ROLES, TrackingError, assign_nodes, build_tracks,
                                         detections_to_nodes, fill_gaps)
from graphirl_envs.geometry import box_iou
from graphirl_envs.xarm.push import XArmPushEnv
from reward_models.data import load_dataset, load_video

TASKS = ["reach", "push", "peg_in_box"]
ENV_IDS = {"reach": "GraphIRL/XArmReach-v0", "push": "GraphIRL/XArmPush-v0", "peg_in_box": "GraphIRL/XArmPegInBox-v0"}
SMALL = HandDemoSettings()  # the default 224-pixel frames, as generated data sets use
ENV_SUCCESS_RADIUS = XArmPushEnv.success_threshold


@pytest.fixture(scope="module")
def demo_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos")
    manifests = {task: generate_hand_dataset(task, root, videos=3, seed=1, failures=1, settings=SMALL,
                                             progress=False) for task in TASKS}
    return root, manifests


@pytest.mark.parametrize("task", TASKS)
def test_generated_sets_pass_validation_with_the_env_node_names(demo_root, task):
    root, manifests = demo_root
    videos = load_dataset(root / task / "boxes")
    assert len(videos) == 3 and all(v.success for v in videos)
    env_nodes = gym.make(ENV_IDS[task], obs_mode="state").unwrapped.node_names
    assert all(v.node_names == env_nodes for v in videos)
    assert all(v.source.embodiment == "hand" and v.source.detector == "opencv-colour" for v in videos)
    truth = load_dataset(root / task / "truth")
    assert [v.num_frames for v in truth] == [v.num_frames for v in videos]
    failures = load_dataset(root / task / "failures" / "boxes")
    assert len(failures) == 1 and not failures[0].success
    for video in videos:
        assert (root / task / video.extra["video"]).is_file()
    assert manifests[task]["videos"] == 3 and json.loads((root / task / "manifest.json").read_text())["videos"] == 3


@pytest.mark.parametrize("task", TASKS)
def test_detector_accuracy_on_generated_videos(demo_root, task):
    accuracy = demo_root[1][task]["detector_accuracy"]
    assert accuracy["mean_iou"] >= 0.7, accuracy
    assert accuracy["frames_all_found"] >= 0.95, accuracy


def test_push_demonstrations_end_with_the_cube_home(demo_root):
    # The cube near the goal's centre, not just inside the 10 cm success radius, ends a
    # video (or the frame limit does): its last frames are the reward's goal.
    for video in load_dataset(demo_root[0] / "push" / "boxes"):
        assert (video.extra["goal_distance"] < SMALL.push_home < ENV_SUCCESS_RADIUS
                or video.num_frames == SMALL.max_frames), video.extra


def test_push_home_outside_the_success_radius_is_refused():
    with pytest.raises(ValueError, match="push_home must be in"):
        record_hand_episode("push", 0, 0, HandDemoSettings(push_home=0.2))


def test_recorded_actions_replay_the_episode():
    # bench_demos times each stage along such a replay.
    episode = record_hand_episode("reach", 3, 1, SMALL)
    assert episode.actions.shape == (len(episode.frames) - 1, 2)
    assert np.abs(episode.actions).max() <= 1.0 and np.abs(episode.actions).max() > 0.05
    rng = episode_rng(3, 1)
    scene = HandScene("reach", sample_appearance("reach", rng), SMALL.frame_size)
    try:
        scene.reset(rng)
        for frame, action in zip(episode.frames, episode.actions):
            assert np.array_equal(scene.render(), frame)
            scene.step(action)
        assert np.array_equal(scene.render(), episode.frames[-1])
    finally:
        scene.close()


def test_demonstration_lengths_vary(demo_root):
    lengths = [v.num_frames for task in TASKS for v in load_dataset(demo_root[0] / task / "boxes")]
    assert len(set(lengths)) >= 5 and min(lengths) >= 20


def test_same_seed_same_data_set_for_any_number_of_workers(tmp_path):
    one = generate_hand_dataset("reach", tmp_path / "a", videos=2, seed=5, settings=SMALL, progress=False,
                                write_videos=False, workers=1)
    two = generate_hand_dataset("reach", tmp_path / "b", videos=2, seed=5, settings=SMALL, progress=False,
                                write_videos=False, workers=2)
    assert one["attempts"] == two["attempts"]
    a = load_dataset(tmp_path / "a" / "reach" / "boxes")
    b = load_dataset(tmp_path / "b" / "reach" / "boxes")
    assert [v.name for v in a] == [v.name for v in b]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.boxes, y.boxes)


def test_appearance_really_varies_across_videos():
    rng = np.random.default_rng(0)
    reach = [sample_appearance("reach", rng) for _ in range(200)]
    markers = {(a.goal_shape, a.goal_colour) for a in reach}
    assert len(markers) == 18  # the paper's 3 shapes x 6 colours
    push = [sample_appearance("push", rng) for _ in range(60)]
    assert len({a.object_shape for a in push}) >= 4 and len({a.object_colour for a in push}) >= 5
    pegs = [sample_appearance("peg_in_box", rng) for _ in range(60)]
    assert len({(a.peg_shape, a.peg_colour) for a in pegs}) >= 12 and len({a.peg_shape for a in pegs}) >= 4
    for looks in (reach, push, pegs):
        cameras = np.array([a.camera_pos for a in looks])
        assert (cameras.std(axis=0) > 0.04).all()
        tables = np.array([a.table_rgb1 for a in looks])
        assert np.histogram(tables.mean(axis=1), bins=5, range=(0, 1))[0].astype(bool).sum() >= 3
        assert len({a.table_texture for a in looks}) == 4
        assert np.ptp([a.light_diffuse for a in looks]) > 0.2
        # Within a video, the saturated colours are distinct (the detector relies on it).
    assert all(a.object_colour != a.goal_colour for a in push)
    assert all(a.peg_colour != a.box_colour for a in pegs)


@pytest.mark.parametrize("task", TASKS)
def test_hand_domain_never_contains_the_xarm(task):
    look = sample_appearance(task, np.random.default_rng(3))
    model = mujoco.MjModel.from_xml_string(build_scene_xml(task, look))
    names = {model.body(i).name for i in range(model.nbody)} | {model.geom(i).name for i in range(model.ngeom)}
    xarm = mujoco.MjModel.from_xml_path(str(graphirl_envs.assets.xarm_scene_path("xarm7.xml")))
    xarm_names = {xarm.body(i).name for i in range(1, xarm.nbody)} | {xarm.geom(i).name for i in range(xarm.ngeom)}
    assert not (names & (xarm_names - {""}))
    assert {"hand", "palm", "thumb"} <= names
    assert model.njnt == len([n for n in ("hand", "object", "peg") if n in names])  # free bodies only, no arm joints


@pytest.mark.parametrize("task", ["reach", "push", "peg_in_box"])
def test_hand_domain_nominal_camera_is_the_env_camera(task):
    # The per-video camera jitter is centred on the env's own third-person camera: a
    # biased nominal view shifts every demonstration box against the robot's boxes.
    # So is PegInBox's second view on the env's side camera.
    look = dataclasses.replace(sample_appearance(task, np.random.default_rng(5)), camera_pos=tuple(CAMERA_POS),
                               camera_target=tuple(CAMERA_TARGET), camera_fovy=50.0)
    if task == "peg_in_box":
        look = dataclasses.replace(look, side_camera_pos=tuple(SIDE_CAMERA_POS),
                                   side_camera_target=tuple(SIDE_CAMERA_TARGET), side_camera_fovy=50.0)
    hand = mujoco.MjModel.from_xml_string(build_scene_xml(task, look))
    hand_data = mujoco.MjData(hand)
    mujoco.mj_forward(hand, hand_data)
    env = gym.make(ENV_IDS[task], obs_mode="state").unwrapped
    env.reset(seed=0)
    assert env.graph_cameras == TASK_CAMERAS[task] and env.node_names == graph_node_names(task)
    for camera in env.graph_cameras:
        hand_cam, env_cam = hand.camera(camera).id, env.model.camera(camera).id
        np.testing.assert_allclose(hand_data.cam_xpos[hand_cam], env.data.cam_xpos[env_cam], atol=1e-6)
        np.testing.assert_allclose(hand_data.cam_xmat[hand_cam], env.data.cam_xmat[env_cam], atol=2e-4)
        assert hand.cam_fovy[hand_cam] == pytest.approx(env.model.cam_fovy[env_cam])
    env.close()


def test_hand_scene_true_boxes_and_control():
    look = sample_appearance("push", np.random.default_rng(4))
    scene = HandScene("push", look, frame_size=96)
    scene.reset(np.random.default_rng(4))
    start = scene.tcp_position().copy()
    for _ in range(5):
        scene.step(np.array([1.0, 0.0]))
    assert scene.tcp_position()[0] - start[0] > 0.15  # moved about 5 cm a step
    boxes, visible = scene.node_boxes()
    assert scene.node_names == ("gripper", "cube", "goal") and visible.all()
    frame = scene.render()
    assert frame.shape == (96, 96, 3)
    scene.close()


def test_hand_scene_frames_larger_than_the_default_buffer(tmp_path):
    scene = HandScene("reach", sample_appearance("reach", np.random.default_rng(0)), frame_size=700)
    scene.reset(np.random.default_rng(0))
    assert scene.render().shape == (700, 700, 3)  # the XML's 640-pixel offscreen buffer grows
    scene.close()
    with pytest.raises(ValueError, match="frame_size must be at least 8"):
        HandScene("reach", sample_appearance("reach", np.random.default_rng(0)), frame_size=0)
    with pytest.raises(ValueError, match=r"expects an RGB uint8 \(H, W, 3\) frame, got uint8 \(0, 0, 3\)"):
        ColourDetector()(np.zeros((0, 0, 3), np.uint8))


def test_push_hands_start_behind_the_object_or_anywhere_clear_of_it_and_the_goal():
    look = sample_appearance("push", np.random.default_rng(0))
    scene = HandScene("push", look, frame_size=64)
    rng = np.random.default_rng(1)
    to_object, to_goal, behind = [], [], []
    for _ in range(60):
        scene.reset(rng)
        hand, obj, goal = scene.tcp_position()[:2], scene.cube_position()[:2], scene.goal_position()[:2]
        to_object.append(np.linalg.norm(hand - obj))
        to_goal.append(np.linalg.norm(hand - goal))
        behind.append(float((hand - obj) @ (goal - obj)) < 0)
    scene.close()
    near = np.array(to_object) < 0.15
    assert 0.3 < near.mean() < 0.7  # about half start right behind the object
    assert all(behind[i] for i in np.flatnonzero(near))
    far_goal = np.array(to_goal)[~near]
    assert far_goal.min() > 0.15 and np.mean(far_goal < 0.3) > 0.1  # some start on the goal's side
    assert np.mean(~np.array(behind)[~near]) > 0.2  # and some in front of the object


def test_an_attempt_the_detector_cannot_follow_is_left_out(monkeypatch):
    import graphirl_envs.demos.generate as generate

    def untrackable(*args, **kwargs):
        raise TrackingError("node 'goal' (static): no object track seen in at least 30% of the frames")

    monkeypatch.setattr(generate, "record_hand_episode", untrackable)
    assert generate._hand_attempt(("push", 0, 7, HandDemoSettings(), False)) == (7, None)


# -------------------------------------------------------------------- detector
def test_colour_detector_finds_drawn_objects_and_skin():
    frame = np.full((120, 160, 3), 128, np.uint8)  # grey background
    red = tuple(int(255 * c) for c in OBJECT_COLOURS["red"])
    cv2.rectangle(frame, (20, 30), (49, 59), red, -1)
    cv2.circle(frame, (110, 80), 15, tuple(int(255 * c) for c in OBJECT_COLOURS["blue"]), -1)
    cv2.rectangle(frame, (100, 10), (129, 29), (224, 172, 140), -1)  # skin tone
    found = {d.label: d for d in ColourDetector()(frame)}
    assert set(found) == {"red object", "blue object", "hand"}
    np.testing.assert_allclose(found["red object"].box, [20 / 160, 30 / 120, 50 / 160, 60 / 120], atol=1e-6)
    assert found["hand"].score > 0.9
    with pytest.raises(ValueError, match="RGB uint8"):
        ColourDetector()(frame[..., 0])


# -------------------------------------------------------------------- tracking
def _det(label, x, score=1.0):
    return Detection(label, np.array([x, 0.4, x + 0.1, 0.5], np.float32), score)


def test_tracking_assigns_roles_by_motion_and_fills_gaps():
    frames = []
    for t in range(20):
        found = [_det("hand", 0.1 + 0.02 * t), _det("red object", 0.6)]  # the static goal
        if t not in (5, 6, 7):
            found.append(_det("blue object", 0.3 + 0.015 * t))  # the pushed cube, hidden for 3 frames
        if t >= 10:
            found = [d for d in found if d.label != "red object"]  # goal covered from frame 10 on
        frames.append(found)
    boxes, mask = detections_to_nodes(frames, TASK_NODE_ROLES["push"], max_gap=5)
    assert mask.all()
    np.testing.assert_allclose(boxes[6, 1, 0], 0.3 + 0.015 * 6, atol=1e-6)  # interpolated
    np.testing.assert_allclose(boxes[15, 2], [0.6, 0.4, 0.7, 0.5], atol=1e-6)  # static: median box
    boxes, mask = detections_to_nodes(frames, TASK_NODE_ROLES["push"], max_gap=2)
    assert not mask[5:8, 1].any() and mask[8:, 1].all()  # the 3-frame gap is too long now


def test_tracking_is_not_fooled_by_a_flickering_clutter_blob_or_a_flickering_cube():
    # A blob seen in every third frame at scattered places: summed across its gaps, its
    # jumps out-moved the pushed cube.
    frames = []
    for t in range(30):
        found = [_det("hand", 0.1 + 0.01 * t), _det("blue object", 0.3 + 0.005 * t), _det("red object", 0.7)]
        if t % 3 == 0:
            found.append(_det("orange object", 0.2 + 0.5 * ((t // 3) % 2)))
        frames.append(found)
    chosen = assign_nodes(build_tracks(frames), TASK_NODE_ROLES["push"])
    expected = {"gripper": "hand", "cube": "blue object", "goal": "red object"}
    assert {node: track.label for node, track in chosen.items()} == expected
    # A cube detected in every other frame, beside a jittering goal, is still the cube.
    rng = np.random.default_rng(0)
    frames = [[_det("hand", 0.1 + 0.01 * t), _det("red object", 0.7 + rng.normal(0, 0.002))]
              + ([_det("blue object", 0.3 + 0.005 * t)] if t % 2 else []) for t in range(60)]
    chosen = assign_nodes(build_tracks(frames), TASK_NODE_ROLES["push"])
    assert {node: track.label for node, track in chosen.items()} == expected


def test_tracks_follow_their_box_and_static_nodes_keep_their_full_extent():
    # Two detections of one label: the track keeps the one overlapping its last box,
    # though the other scores higher.
    frames = [[_det("blue object", 0.30)], [_det("blue object", 0.31), _det("blue object", 0.8, score=2.0)]]
    assert build_tracks(frames)["blue object"].boxes[1, 0] == pytest.approx(0.31)
    # A static goal partly covered in some frames (a smaller box) keeps its full box.
    frames = []
    for t in range(12):
        goal = _det("red object", 0.6)
        if t < 7:  # most frames: a median of all boxes would be the covered one
            goal = Detection("red object", np.array([0.6, 0.4, 0.65, 0.5], np.float32), 1.0)
        frames.append([_det("hand", 0.1 + 0.01 * t), goal])
    boxes, mask = detections_to_nodes(frames, TASK_NODE_ROLES["reach"], max_gap=2)
    np.testing.assert_allclose(boxes[:, 1], np.tile([0.6, 0.4, 0.7, 0.5], (12, 1)), atol=1e-6)
    # A hand seen in a fifth of the frames is clutter, not the hand.
    frames = [[_det("red object", 0.6)] + ([_det("hand", 0.1)] if t % 5 == 0 else []) for t in range(20)]
    with pytest.raises(TrackingError, match="no free hand track seen in at least 30%"):
        detections_to_nodes(frames, TASK_NODE_ROLES["reach"])


def test_tracking_with_explicit_labels_and_clear_errors():
    frames = [[_det("cup", 0.2), _det("person", 0.5 + 0.01 * t), _det("plate", 0.7)] for t in range(10)]
    boxes, mask = detections_to_nodes(frames, TASK_NODE_ROLES["push"], labels={"gripper": "person", "goal": "plate"})
    np.testing.assert_allclose(boxes[:, 2, 0], 0.7)
    with pytest.raises(TrackingError, match="no detection labelled 'hand'"):
        detections_to_nodes(frames, TASK_NODE_ROLES["push"], labels={"gripper": "hand"})
    with pytest.raises(TrackingError, match="no free hand track"):
        detections_to_nodes(frames, TASK_NODE_ROLES["reach"])
    hand_frames = [[_det("hand", 0.2 + 0.01 * t), _det("cup", 0.5)] for t in range(10)]
    with pytest.raises(TrackingError, match=r"no free hand track .*hand 100%, taken by node 'cube'"):
        detections_to_nodes(hand_frames, TASK_NODE_ROLES["push"], labels={"cube": "hand"})
    with pytest.raises(TrackingError, match="no detections"):
        detections_to_nodes([[], []], TASK_NODE_ROLES["reach"])
    with pytest.raises(TrackingError, match="does not have"):
        detections_to_nodes(frames, TASK_NODE_ROLES["reach"], labels={"cube": "cup"})
    with pytest.raises(TrackingError, match=r"one detector label to several nodes: \['cup'\]"):
        detections_to_nodes(frames, TASK_NODE_ROLES["push"], labels={"cube": "cup", "goal": "cup"})


def test_fill_gaps_marks_unseen_nodes():
    tracks = build_tracks([[_det("hand", 0.1)], [], [], [_det("hand", 0.2)]])
    boxes, seen = fill_gaps(tracks["hand"], static=False, max_gap=1)
    assert seen.tolist() == [True, False, False, True] and not boxes[1].any()


# -------------------------------------------------------------------- ingestion
@pytest.mark.parametrize("task", TASKS)
def test_video_round_trip_gives_the_same_boxes(demo_root, task):
    root = demo_root[0]
    for generated in load_dataset(root / task / "boxes"):
        ingested = ingest_video(root / task / generated.extra["video"], task)
        assert ingested.num_frames == generated.num_frames
        # One video is one view: PegInBox's side-view nodes are not in it.
        assert ingested.node_names == tuple(TASK_NODE_ROLES[task])
        first_view = [generated.node_names.index(n) for n in ingested.node_names]
        iou = box_iou(ingested.boxes, generated.boxes[:, first_view])
        assert iou.mean() >= 0.7 and np.median(iou) >= 0.75, (task, iou.mean(axis=0))


def test_ingest_frame_folder(tmp_path, demo_root):
    root = demo_root[0]
    video = load_dataset(root / "reach" / "boxes")[0]
    capture = cv2.VideoCapture(str(root / "reach" / video.extra["video"]))
    folder = tmp_path / "frames"
    folder.mkdir()
    index = 0
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        cv2.imwrite(str(folder / f"{index:06d}.png"), frame)
        index += 1
    ingested = ingest_video(folder, "reach", fps=25.0)
    assert ingested.num_frames == video.num_frames and ingested.fps == 25.0


def test_frame_folders_keep_their_whole_name(tmp_path, demo_root, monkeypatch):
    root = demo_root[0]
    video = load_dataset(root / "reach" / "boxes")[0]
    capture = cv2.VideoCapture(str(root / "reach" / video.extra["video"]))
    takes = [tmp_path / "take.1", tmp_path / "take.2"]
    for take in takes:
        take.mkdir()
    for index in range(20):
        ok, frame = capture.read()
        assert ok
        for take in takes:
            cv2.imwrite(str(take / f"{index:06d}.png"), frame)
    written = ingest(takes, "reach", tmp_path / "out", fps=25.0, progress=False)
    assert [p.name for p in written] == ["take.1.npz", "take.2.npz"]
    before = written[1].read_bytes()
    with pytest.raises(IngestError, match=r"already holds \['take.2.npz'\]; pass --overwrite"):
        ingest(takes[1:], "reach", tmp_path / "out", fps=12.5, progress=False)
    assert written[1].read_bytes() == before
    ingest(takes[1:], "reach", tmp_path / "out", fps=12.5, progress=False, overwrite=True)
    assert load_video(written[1]).fps == 12.5
    monkeypatch.chdir(takes[0])  # "." is the folder it names
    (here,) = ingest([Path(".")], "reach", tmp_path / "here", fps=25.0, progress=False)
    assert here == tmp_path / "here" / "take.1.npz" and load_video(here).extra["input"] == "take.1"


def test_a_set_is_never_written_over_an_earlier_one(tmp_path):
    generate_hand_dataset("reach", tmp_path, videos=2, seed=5, settings=SMALL, progress=False, write_videos=False)
    with pytest.raises(FileExistsError, match=r"reach already holds a data set; pass --overwrite"):
        generate_hand_dataset("reach", tmp_path, videos=1, seed=6, settings=SMALL, progress=False, write_videos=False)
    assert len(load_dataset(tmp_path / "reach" / "boxes")) == 2  # untouched
    manifest = generate_hand_dataset("reach", tmp_path, videos=1, seed=6, settings=SMALL, progress=False,
                                     write_videos=False, overwrite=True)
    videos = load_dataset(tmp_path / "reach" / "boxes")
    assert manifest["videos"] == 1 and len(videos) == 1  # no video of the first run is left
    generate_sweep_dataset("LongStick", "Standard", tmp_path, episodes=1, progress=False)
    with pytest.raises(FileExistsError, match="LongStick already holds a data set"):
        generate_sweep_dataset("LongStick", "Standard", tmp_path, episodes=1, seed=1, progress=False)


def test_the_command_refuses_an_earlier_set_before_writing_any(tmp_path, capsys):
    generate_sweep_dataset("LongStick", "Standard", tmp_path, episodes=1, progress=False)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    for argv in (["sweep", "--embodiment", "LongStick", "--variant", "Standard"], ["all", "--scale", "0.01"]):
        with pytest.raises(SystemExit):  # a usage error, and `all` stops before its first set
            generate_main([*argv, "--out", str(tmp_path), "--no-progress"])
        assert "LongStick already holds a data set; pass --overwrite" in capsys.readouterr().err
        assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_an_interrupted_set_leaves_nothing_a_later_run_would_take_for_a_whole_set(tmp_path, monkeypatch):
    import reward_models.data

    root = tmp_path / "sweep" / "Standard" / "LongStick"
    generate_sweep_dataset("LongStick", "Standard", tmp_path, episodes=1, progress=False)
    before = load_dataset(root / "boxes")
    original, calls = reward_models.data.save_video, []

    def interrupted(*args, **kwargs):
        calls.append(args[0])
        if len(calls) == 2:
            raise KeyboardInterrupt
        return original(*args, **kwargs)

    monkeypatch.setattr(reward_models.data, "save_video", interrupted)
    for out, overwrite in ((tmp_path / "fresh", False), (tmp_path, True)):
        calls.clear()
        with pytest.raises(KeyboardInterrupt):
            generate_sweep_dataset("LongStick", "Standard", out, episodes=3, seed=1, progress=False,
                                   overwrite=overwrite)
        assert len(calls) == 2 and not list(calls[0].parents[2].glob(".*"))  # the staging folder is gone
    assert not (tmp_path / "fresh" / "sweep" / "Standard" / "LongStick").exists()
    after = load_dataset(root / "boxes")  # an interrupted overwrite keeps the earlier set whole
    assert [v.name for v in after] == [v.name for v in before] and (root / "manifest.json").is_file()
    monkeypatch.setattr(reward_models.data, "save_video", original)
    # Interrupted while the finished set takes the old one's place: the old one goes back.
    rename = Path.rename

    def interrupted_move(self, target):
        if self.name.endswith(".incomplete"):
            raise KeyboardInterrupt
        return rename(self, target)

    monkeypatch.setattr(Path, "rename", interrupted_move)
    with pytest.raises(KeyboardInterrupt):
        generate_sweep_dataset("LongStick", "Standard", tmp_path, episodes=1, seed=2, progress=False, overwrite=True)
    monkeypatch.setattr(Path, "rename", rename)
    assert [v.name for v in load_dataset(root / "boxes")] == [v.name for v in before]
    (root.parent / ".LongStick.incomplete").mkdir()  # another run writing this set (or a killed one)
    with pytest.raises(FileExistsError, match=r"\.LongStick\.incomplete exists: another run is writing this set"):
        generate_sweep_dataset("LongStick", "Standard", tmp_path, episodes=1, progress=False, overwrite=True)


@pytest.mark.parametrize("argv, message", [
    (["hand", "--task", "reach", "--videos", "0"], "at least 1 successful episode, got 0"),
    (["sweep", "--embodiment", "Gripper", "--variant", "Standard", "--episodes", "0"], "at least 1 successful"),
    (["hand", "--task", "reach", "--failures", "-1"], "--failures must be 0 or more"),
    (["all", "--push-home", "0.2"], r"--push-home: push_home must be in \(0, 0.1\] m, got 0.2"),
    (["all", "--scale", "0"], "--scale must be a positive finite number, got 0"),
    (["all", "--scale", "nan"], "--scale must be a positive finite number, got nan"),
    (["all", "--scale", "inf"], "--scale must be a positive finite number, got inf"),
    (["hand", "--task", "reach", "--seed", "-1"], "--seed must be 0 or more, got -1"),
    (["sweep", "--embodiment", "Gripper", "--variant", "Standard", "--seed", "-1"], "--seed must be 0 or more"),
    (["hand", "--task", "reach", "--frame-size", "16"], "--frame-size must be an even number of pixels, at least 32"),
    (["all", "--frame-size", "101"], "--frame-size must be an even number"),
    (["hand", "--task", "reach", "--workers", "0"], "--workers must be from 1 to this machine's"),
    (["all", "--workers", "100000"], "--workers must be from 1 to this machine's"),
])
def test_bad_generation_arguments_are_refused_before_anything_is_written(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit):
        generate_main([*argv, "--out", str(tmp_path / "out"), "--no-progress"])
    assert re.search(message, capsys.readouterr().err)
    assert not (tmp_path / "out").exists()


def test_generation_refuses_an_unwritable_out_and_a_killed_runs_staging_folder_up_front(tmp_path, capsys):
    (tmp_path / "a_file").write_text("")
    with pytest.raises(SystemExit):
        generate_main(["sweep", "--embodiment", "Gripper", "--variant", "Standard", "--out", str(tmp_path / "a_file"),
                       "--no-progress"])
    assert "--out: " in capsys.readouterr().err
    # `all` checks every set's staging folder before the first set: a killed run's, here the last set's.
    staging = tmp_path / "out" / "sweep" / "Diverse" / ".LongStick.incomplete"
    staging.mkdir(parents=True)
    with pytest.raises(SystemExit):
        generate_main(["all", "--scale", "0.001", "--out", str(tmp_path / "out"), "--no-progress"])
    assert ".LongStick.incomplete exists: another run is writing this set, or one was killed" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["sweep"]  # no set was written


def test_a_detector_that_follows_nothing_stops_generation_with_an_error(tmp_path, monkeypatch):
    from graphirl_envs.demos import generate

    monkeypatch.setattr(generate, "_hand_attempt", lambda job: (job[2], None))  # every attempt untracked
    with pytest.raises(generate.UntrackableError, match=r"could not follow 30 attempts in a row .*use larger frames"):
        generate.generate_hand_dataset("reach", tmp_path, videos=1, workers=1, progress=False)
    assert not list(tmp_path.iterdir()), "nothing left behind"


def test_frame_folders_of_other_formats_and_mixed_sizes(tmp_path):
    mixed = tmp_path / "mixed_formats"
    mixed.mkdir()
    for index in range(4):
        cv2.imwrite(str(mixed / f"{index}.{'png' if index < 2 else 'ppm'}"), np.full((4, 6, 3), index, np.uint8))
    frames, _ = read_frames(mixed)
    assert [int(frame[0, 0, 0]) for frame in frames] == [0, 1, 2, 3]
    cv2.imwrite(str(mixed / "4.png"), np.zeros((8, 6, 3), np.uint8))
    with pytest.raises(IngestError, match=r"4\.png: frame of 6x8 pixels, but 0\.png is 6x4"):
        list(read_frames(mixed)[0])


def test_a_dot_name_is_written_as_a_name_data_sets_read():
    assert input_name(Path("/data/.take/")) == "take" and input_name("clip.1.mp4") == "clip.1"
    with pytest.raises(IngestError, match="no output name left"):
        input_name("/data/..mp4")


def test_frame_folders_are_read_in_frame_number_order(tmp_path):
    for index in range(12):  # ffmpeg's default %d.png names: 0.png ... 11.png
        cv2.imwrite(str(tmp_path / f"{index}.png"), np.full((4, 4, 3), index, np.uint8))
    frames, fps = read_frames(tmp_path)
    assert [int(frame[0, 0, 0]) for frame in frames] == list(range(12)) and fps is None


def test_inputs_that_would_write_the_same_file_are_refused_before_any_work(tmp_path):
    with pytest.raises(IngestError, match=r"overwrite each other.*'clip': \['day1/clip.mp4', 'day2/clip.mp4'\]"):
        ingest([Path("day1/clip.mp4"), Path("day2/clip.mp4")], "push", tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


def test_ingest_errors_name_the_problem(tmp_path):
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"this is not a video")
    with pytest.raises(IngestError, match="broken.mp4"):
        ingest_video(broken, "push")
    with pytest.raises(IngestError, match="no such video file"):
        ingest_video(tmp_path / "missing.mp4", "push")
    (tmp_path / "empty").mkdir()
    with pytest.raises(IngestError, match="no frame images"):
        ingest_video(tmp_path / "empty", "push")
    dark = tmp_path / "dark.mp4"
    writer = cv2.VideoWriter(str(dark), cv2.VideoWriter_fourcc(*"mp4v"), 25, (64, 64))
    for _ in range(10):
        writer.write(np.zeros((64, 64, 3), np.uint8))
    writer.release()
    with pytest.raises(IngestError, match="no detections"):
        ingest_video(dark, "push")
    with pytest.raises(IngestError, match="unknown task 'pushing'"):
        ingest_video(dark, "pushing")


def test_ingest_command_line(tmp_path, demo_root, capsys):
    from graphirl_envs.demos.ingest import main

    root = demo_root[0]
    video = load_dataset(root / "push" / "boxes")[0]
    main([str(root / "push" / video.extra["video"]), "--task", "push", "--out", str(tmp_path / "out"), "--no-progress"])
    (written,) = (tmp_path / "out").glob("*.npz")
    assert load_video(written).node_names == ("gripper", "cube", "goal") and load_video(written).success
    # Failed takes, marked so: training skips them and evaluation scores them as failures.
    main([str(root / "push" / video.extra["video"]), "--task", "push", "--out", str(tmp_path / "failed"), "--no-progress",
          "--failed"])
    (failed,) = (tmp_path / "failed").glob("*.npz")
    assert not load_video(failed).success
    with pytest.raises(SystemExit):
        main([str(written), "--task", "fly", "--out", str(tmp_path / "x"), "--no-progress"])
    assert "invalid choice: 'fly'" in capsys.readouterr().err
    with pytest.raises(SystemExit, match=r"no frame images .*; it holds video files \(\d+\): pass them as files .*\.mp4"):
        main([str(root / "push" / "videos"), "--task", "push", "--out", str(tmp_path / "x"), "--no-progress"])
    # A good input followed by a broken one: the whole call fails and writes nothing.
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"this is not a video")
    with pytest.raises(SystemExit, match="broken.mp4"):
        main([str(root / "push" / video.extra["video"]), str(broken), "--task", "push", "--out",
              str(tmp_path / "partial"), "--no-progress"])
    assert not (tmp_path / "partial").exists()
    # Outputs that cannot be written, and bad options, are refused before any input is read.
    take = str(root / "push" / video.extra["video"])
    blocked = tmp_path / "blocked"
    (blocked / Path(take).with_suffix(".npz").name).mkdir(parents=True)
    for args, message in [(["--out", str(written)], r"output folder: .*\.npz is a file, not a folder"),
                          (["--out", str(blocked), "--overwrite"], r"folders where the outputs would go"),
                          (["--out", str(tmp_path / "y"), "--label", "cube"], r"--label expects NODE=DETECTOR_LABEL"),
                          (["--out", str(tmp_path / "y"), "--max-gap", "-1"], r"must be >= 0 frames, got -1")]:
        with pytest.raises(SystemExit, match=message):
            main([take, "--task", "push", "--no-progress", *args])
    assert not (tmp_path / "y").exists()


# -------------------------------------------------------------------- sweep
def test_sweep_demonstrations(tmp_path):
    manifest = generate_sweep_dataset("LongStick", "Diverse", tmp_path, episodes=2, seed=0, failures=1, progress=False)
    videos = load_dataset(tmp_path / "sweep" / "Diverse" / "LongStick" / "boxes")
    assert len(videos) == 2 and all(v.success for v in videos) and manifest["episodes"] == 2
    assert videos[0].node_names == ("robot", "block_0", "block_1", "block_2", "goal")
    assert videos[0].source.embodiment == "longstick" and videos[0].source.domain == "diverse"
    failures = load_dataset(tmp_path / "sweep" / "Diverse" / "LongStick" / "failures" / "boxes")
    assert len(failures) == 1 and not failures[0].success
