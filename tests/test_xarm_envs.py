"""xArm7 environments: API conformance, determinism, control, boxes, bad input."""

from __future__ import annotations

import itertools
import pickle

import cv2
import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import graphirl_envs
from graphirl_envs.geometry import box_iou, mask_to_box
from graphirl_envs.xarm.expert import EXPERTS

XARM_IDS = [f"GraphIRL/{name}" for name in graphirl_envs.XARM_TASKS]


def rollout(env, seed, steps, action_seed=0):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    trajectory = [obs]
    rewards = []
    for _ in range(steps):
        obs, reward, _, _, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        trajectory.append(obs)
        rewards.append(reward)
    return trajectory, rewards


def assert_same_obs(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    else:
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("env_id", XARM_IDS)
@pytest.mark.parametrize("obs_mode", ["multiview", "state"])
def test_gymnasium_check_env(env_id, obs_mode):
    env = gym.make(env_id, obs_mode=obs_mode, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    frame = env.unwrapped.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    env.close()


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_check_env_without_render(env_id):
    env = gym.make(env_id, obs_mode="state")
    check_env(env.unwrapped)
    assert env.unwrapped.render() is None


@pytest.mark.parametrize("env_id", XARM_IDS)
@pytest.mark.parametrize("obs_mode", ["multiview", "state"])
def test_stable_baselines3_check_env(env_id, obs_mode):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, obs_mode=obs_mode)
    sb3_check_env(env, warn=False)


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_spaces_and_registration(env_id):
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == 50
    n_nodes = len(env.unwrapped.node_names)
    obs, info = env.reset(seed=0)
    assert obs["third_person"].shape == obs["first_person"].shape == (84, 84, 3)
    assert obs["boxes"].shape == (n_nodes, 4) and obs["boxes"].dtype == np.float32
    assert np.all((obs["boxes"] >= 0) & (obs["boxes"] <= 1))
    assert info["boxes"].shape == (n_nodes, 4) and info["boxes_visible"].all()
    small = gym.make(env_id, image_size=48)
    assert small.reset(seed=0)[0]["first_person"].shape == (48, 48, 3)


@pytest.mark.parametrize("env_id", XARM_IDS)
@pytest.mark.parametrize("obs_mode", ["multiview", "state"])
def test_same_seed_same_rollout_different_seed_differs(env_id, obs_mode):
    env = gym.make(env_id, obs_mode=obs_mode)
    first, rewards_a = rollout(env, seed=7, steps=20)
    second, rewards_b = rollout(env, seed=7, steps=20)
    for a, b in zip(first, second):
        assert_same_obs(a, b)
    assert rewards_a == rewards_b
    other, _ = rollout(env, seed=8, steps=1)
    key = "state" if obs_mode == "multiview" else None
    start_a = first[0][key] if key else first[0]
    start_b = other[0][key] if key else other[0]
    boxes_a = env.reset(seed=7)[1]["boxes"]
    boxes_b = env.reset(seed=8)[1]["boxes"]
    assert not np.array_equal(boxes_a, boxes_b) or not np.array_equal(start_a, start_b)


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_initial_state_is_randomised(env_id):
    env = gym.make(env_id, obs_mode="state")
    starts = np.array([env.reset(seed=s)[0] for s in range(20)])
    varying = starts.std(axis=0) > 1e-6
    # TCP x and y, and the goal or object position, all vary between episodes.
    assert varying[0] and varying[1]
    assert varying[6:].any()


def test_push_never_starts_solved_or_with_the_gripper_on_the_cube():
    from graphirl_envs.xarm.push import START_CLEARANCE

    env = gym.make("GraphIRL/XArmPush-v0", obs_mode="state")
    for seed in range(200):
        info = env.reset(seed=seed)[1]
        assert not info["is_success"] and info["gripper_to_cube_distance"] >= START_CLEARANCE, (seed, info)


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_pickle_round_trip_continues_identically(env_id):
    env = gym.make(env_id)
    env.reset(seed=3)
    for _ in range(5):
        env.step(env.action_space.sample())
    clone = pickle.loads(pickle.dumps(env))
    action = np.full(env.action_space.shape, 0.5, dtype=np.float32)
    a = env.step(action)
    b = clone.step(action)
    assert_same_obs(a[0], b[0])
    assert a[1] == b[1]
    clone.close()
    env.close()


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_close_twice_is_safe(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()
    env.close()


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_consecutive_observations_share_no_memory(env_id):
    env = gym.make(env_id)
    obs, info = env.reset(seed=0)
    nxt, _, _, _, next_info = env.step(env.action_space.sample())
    for key in obs:
        assert not np.shares_memory(obs[key], nxt[key]), key
    assert not np.shares_memory(info["boxes"], next_info["boxes"])
    assert not np.shares_memory(obs["boxes"], info["boxes"]) and not np.shares_memory(nxt["boxes"], next_info["boxes"])
    state_env = gym.make(env_id, obs_mode="state")
    s0, _ = state_env.reset(seed=0)
    s1, *_ = state_env.step(state_env.action_space.sample())
    assert not np.shares_memory(s0, s1)


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_no_observation_element_is_constant(env_id):
    env = gym.make(env_id, obs_mode="state")
    expert = EXPERTS[type(env.unwrapped)](env, noise_scale=0.5, seed=0)  # moves the objects too
    values = []
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        values.append(obs)
        for _ in range(50):
            obs, *_ = env.step(expert.act())
            values.append(obs)
    spread = np.ptp(np.array(values), axis=0)
    # The goal's height is the table top in Reach and Push; everything else moves.
    constant = np.flatnonzero(spread < 1e-9)
    goal_z = {"GraphIRL/XArmReach-v0": [8], "GraphIRL/XArmPush-v0": [21], "GraphIRL/XArmPegInBox-v0": [11]}
    assert set(constant) <= set(goal_z[env_id]), constant


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_reward_is_negative_squared_goal_distance(env_id):
    env = gym.make(env_id, obs_mode="state")
    env.reset(seed=1)
    threshold = env.unwrapped.success_threshold
    # The state vector ends with goal minus object; Reach and Push measure it in 2-D.
    axes = 3 if env_id == "GraphIRL/XArmPegInBox-v0" else 2
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert isinstance(reward, float) and np.isfinite(reward)
        offset = obs[-3:][:axes].astype(np.float64)
        assert reward == pytest.approx(-(offset @ offset), rel=1e-5)
        assert reward == pytest.approx(-info["goal_distance"] ** 2)
        assert info["is_success"] == (info["goal_distance"] < threshold)
        assert terminated is False


def test_episode_success_is_sticky():
    env = gym.make("GraphIRL/XArmReach-v0", obs_mode="state")
    expert = EXPERTS[type(env.unwrapped)](env)
    env.reset(seed=0)
    for _ in range(20):
        _, _, _, _, info = env.step(expert.act())
    assert info["is_success"] and info["episode_success"]
    away = np.array([-1.0, 0.0], dtype=np.float32)
    for _ in range(10):
        _, _, _, _, info = env.step(away)
    assert not info["is_success"] and info["episode_success"]


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_info_boxes_match_multiview_boxes_in_state_mode(env_id):
    multiview, _ = rollout(gym.make(env_id), seed=5, steps=5)
    state_env = gym.make(env_id, obs_mode="state")
    state_env.reset(seed=5)
    rng = np.random.default_rng(0)
    for obs in multiview[1:]:
        _, _, _, _, info = state_env.step(rng.uniform(-1, 1, state_env.action_space.shape).astype(np.float32))
        np.testing.assert_array_equal(info["boxes"], obs["boxes"])


# ---------------------------------------------------------------- control
def test_tcp_tracks_commands_at_rest_and_links_move():
    env = gym.make("GraphIRL/XArmPegInBox-v0", obs_mode="state").unwrapped
    env.reset(seed=0)
    joints_before = env.data.qpos[env._arm_qpos].copy()
    for action in ([1, 0.5, -0.3], [0, -1, 0.4], [-0.6, 0.2, 0.2]):
        for _ in range(3):
            env.step(np.array(action, dtype=np.float32))
        for _ in range(6):
            env.step(np.zeros(3, dtype=np.float32))
        assert np.linalg.norm(env.tcp_position() - env._target) < 0.003
    assert np.abs(env.data.qpos[env._arm_qpos] - joints_before).max() > 0.1


def test_arm_joints_stay_within_their_limits_under_random_actions():
    # The TCP weld is stiff; with MuJoCo's default (softer) limits it dragged joints past
    # their stops: 0.21 rad over these 30 PegInBox episodes, up to 1.4 rad over 200.
    env = gym.make("GraphIRL/XArmPegInBox-v0", obs_mode="state")
    task = env.unwrapped
    joints = [task.model.joint(f"joint{i}").id for i in range(1, 8)]
    lower, upper = task.model.jnt_range[joints].T
    worst = 0.0
    for seed in range(30):
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(50):
            env.step(rng.uniform(-1, 1, 3).astype(np.float32))
            q = task.data.qpos[task._arm_qpos]
            worst = max(worst, float(np.maximum(lower - q, q - upper).max()))
    assert worst < 0.05, worst


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_workspace_clamp_has_no_overshoot(env_id):
    env = gym.make(env_id, obs_mode="state").unwrapped
    low, high = env.workspace.low, env.workspace.high
    # The command never leaves the workspace; the arm follows it within the weld's
    # transient: under 3 mm in the plane, up to 1.5 cm when PegInBox dives full speed
    # into the low corner next to the base, where the arm is folded nearly flat.
    transient = 0.015 if env.action_axes == 3 else 0.003
    for corner in itertools.product((-1.0, 1.0), repeat=env.action_axes):
        env.reset(seed=2)
        for _ in range(20):
            env.step(np.array(corner, dtype=np.float32))
            assert np.all(env._target <= high) and np.all(env._target >= low)
            tcp = env.tcp_position()
            assert np.all(tcp <= high + transient) and np.all(tcp >= low - transient), tcp
        for _ in range(10):
            env.step(np.zeros(env.action_axes, dtype=np.float32))
        tcp = env.tcp_position()
        assert np.all(tcp <= high + 0.002) and np.all(tcp >= low - 0.002), tcp


@pytest.mark.parametrize("seed", range(4))
def test_peg_never_passes_through_table_or_box(seed):
    env = gym.make("GraphIRL/XArmPegInBox-v0", obs_mode="state").unwrapped
    env.reset(seed=seed)
    box = env.goal_position().copy()
    # In line with the box, straight down beside it onto the table, then sideways into its wall.
    for _ in range(8):
        env.step(np.array([0.0, np.clip((box[1] - env.tcp_position()[1]) / 0.05, -1, 1), 0.0], dtype=np.float32))
    for _ in range(15):
        env.step(np.array([0.0, 0.0, -1.0], dtype=np.float32))
        assert env.peg_position()[2] - 0.035 > 0.58 - 0.005
    toward_box = np.sign(box[0] - env.peg_position()[0])
    for _ in range(20):
        env.step(np.array([toward_box, 0.0, 0.0], dtype=np.float32))
        # The arm stops with the peg: the command never leads it by more than the limit,
        # so the weld that holds the peg stretches no further.
        held_at = env.peg_position() + np.array([0.0, 0.0, graphirl_envs.xarm.peg_in_box.PEG_BELOW_TCP])
        assert np.linalg.norm(env._target - held_at) <= env.max_command_lead + 0.002  # the peg moved in the step
        assert np.linalg.norm(env.peg_position() - env.tcp_position()) < env.max_command_lead + 0.01
    near_wall_x = box[0] - toward_box * 0.13
    assert toward_box * (near_wall_x - env.peg_position()[0]) > 0.03 - 0.006  # peg stops at the wall


def test_push_fingers_stay_above_table():
    env = gym.make("GraphIRL/XArmPush-v0", obs_mode="state").unwrapped
    env.reset(seed=0)
    finger = env.model.geom("left_finger").id
    for _ in range(50):
        env.step(env.action_space.sample())
        bottom = env.data.geom_xpos[finger][2] - env.model.geom_size[finger][2]
        assert bottom > 0.58


def test_tcp_speed_within_a_step_stays_near_the_commanded_speed(monkeypatch):
    env = gym.make("GraphIRL/XArmReach-v0", obs_mode="state").unwrapped
    env.reset(seed=0)
    nominal = env.action_scale / (env.substeps * env.model.opt.timestep)
    step, peak = mujoco.mj_step, [0.0]

    def timed_step(model, data, nstep=1):
        for _ in range(nstep):
            before = env.tcp_position().copy()
            step(model, data)
            peak[0] = max(peak[0], float(np.linalg.norm(env.tcp_position() - before)) / model.opt.timestep)

    monkeypatch.setattr(mujoco, "mj_step", timed_step)
    for _ in range(6):
        env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert 0.9 * nominal < peak[0] < 1.15 * nominal


def test_push_struck_cube_stays_upright_and_no_faster_than_the_gripper_drives_it():
    """Driving straight at the cube at full speed: it slides on, never tips, never bounces off."""
    env = gym.make("GraphIRL/XArmPush-v0", obs_mode="state").unwrapped
    nominal = env.action_scale / (env.substeps * env.model.opt.timestep)
    table = env.model.geom("table_top")
    table_centre, table_half = env.data.geom_xpos[table.id][:2], table.size[:2] - env.cube_half_size
    rest_height = env.cube_position()[2]
    for seed in range(12):
        env.reset(seed=seed)
        for _ in range(15):
            towards = env.cube_position()[:2] - env.tcp_position()[:2]
            env.step((towards / np.abs(towards).max()).astype(np.float32))
            if (np.abs(env.cube_position()[:2] - table_centre) > table_half).any():
                break  # pushed over the table's edge: it falls, as it should
            cube_velocity = env.data.qvel[env._cube_dof : env._cube_dof + 3]
            assert np.linalg.norm(cube_velocity[:2]) < 1.5 * nominal, seed
            assert abs(env.cube_position()[2] - rest_height) < 0.01, seed


# ---------------------------------------------------------------- boxes
def _segmentation(env, renderer, camera="third_person", hide_others_of=None):
    """Segmentation render of a camera, optionally of one node alone."""
    model = env.model
    saved = model.geom_group.copy()
    if hide_others_of is not None:
        keep = np.zeros(model.ngeom, dtype=bool)
        keep[list(env.node_geom_ids[hide_others_of])] = True
        model.geom_group[~keep] = 5  # a group the renderer does not draw
    renderer.update_scene(env.data, camera=camera)
    seg = renderer.render()
    model.geom_group[:] = saved
    geom_ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
    return geom_ids


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_projected_boxes_agree_with_segmentation(env_id):
    env = gym.make(env_id, obs_mode="state").unwrapped
    size = 160
    renderer = mujoco.Renderer(env.model, size, size)
    renderer.enable_segmentation_rendering()
    ious = []
    rng = np.random.default_rng(0)
    for seed in range(12):
        env.reset(seed=seed)
        for _ in range(int(rng.integers(0, 25))):
            env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        boxes, visible = env.node_boxes()
        scenes = {camera: _segmentation(env, renderer, camera) for camera in env.graph_cameras}
        for i, node in enumerate(env.node_names):
            camera = env.node_cameras[node]
            ids = list(env.node_geom_ids[node])
            alone = np.isin(_segmentation(env, renderer, camera, hide_others_of=node), ids)
            seen = np.isin(scenes[camera], ids)
            if alone.sum() < 20 or seen.sum() < 0.95 * alone.sum():
                continue  # occluded (or too small to judge): the criterion is for unoccluded objects
            assert visible[i]
            ious.append(float(box_iou(boxes[i], mask_to_box(seen))))
    renderer.close()
    assert len(ious) >= 12, "too few unoccluded objects to judge"
    assert min(ious) >= 0.7, (min(ious), np.mean(ious))


def test_node_outside_the_view_is_flagged():
    env = gym.make("GraphIRL/XArmReach-v0", obs_mode="state").unwrapped
    env.reset(seed=0)
    env.data.mocap_pos[env._goal_mocap] = [5.0, 5.0, 0.58]  # far outside the camera's view
    mujoco.mj_forward(env.model, env.data)
    boxes, visible = env.node_boxes()
    assert visible.tolist() == [True, False]
    assert np.all((boxes >= 0) & (boxes <= 1))


def test_peg_in_box_side_view_tells_depth_along_the_third_person_ray():
    # One camera sees a peg on the box floor and one higher up, nearer to it on the
    # same ray, at one image position: the graph's second view must tell them apart.
    env = gym.make("GraphIRL/XArmPegInBox-v0", obs_mode="state").unwrapped
    assert env.node_names == ("peg", "box", "peg@side", "box@side")
    env.reset(seed=0)
    camera = env.data.cam_xpos[env.model.camera("third_person").id].copy()
    on_floor = env.goal_position() + [0.0, 0.0, 0.035]
    peg, peg_side, q = env.node_names.index("peg"), env.node_names.index("peg@side"), env._peg_qpos
    centres = []
    for towards_camera in (0.0, 0.25):
        env.data.qpos[q : q + 3] = on_floor + towards_camera * (camera - on_floor)
        env.data.qpos[q + 3 : q + 7] = [1.0, 0.0, 0.0, 0.0]
        mujoco.mj_kinematics(env.model, env.data)
        boxes, visible = env.node_boxes()
        assert visible.all()
        centres.append(0.5 * (boxes[:, :2] + boxes[:, 2:]))
    assert np.linalg.norm(centres[1][peg] - centres[0][peg]) < 0.01
    assert np.linalg.norm(centres[1][peg_side] - centres[0][peg_side]) > 0.1


def test_graph_cameras_choose_the_views():
    one_view = gym.make("GraphIRL/XArmPegInBox-v0", obs_mode="multiview", image_size=32,
                        graph_cameras=["third_person"])
    obs, info = one_view.reset(seed=0)
    assert one_view.unwrapped.node_names == ("peg", "box") and obs["boxes"].shape == info["boxes"].shape == (2, 4)
    two_views = gym.make("GraphIRL/XArmPegInBox-v0", obs_mode="state")
    _, info2 = two_views.reset(seed=0)
    np.testing.assert_array_equal(info2["boxes"][:2], info["boxes"])  # same third-person boxes
    with pytest.raises(ValueError, match=r"graph_cameras must be distinct cameras of scene_push.xml .*'nowhere'"):
        gym.make("GraphIRL/XArmPush-v0", graph_cameras=["nowhere"])
    with pytest.raises(ValueError, match="moves with a body"):
        gym.make("GraphIRL/XArmPush-v0", graph_cameras=["third_person", "first_person"])


def test_rollout_picture_shows_every_view_of_the_graph():
    from graphirl_envs.cli import views_with_boxes

    for env_id, panels in (("GraphIRL/XArmPush-v0", 2), ("GraphIRL/XArmPegInBox-v0", 3)):  # PegInBox: + side
        env = gym.make(env_id, image_size=32)
        env.reset(seed=0)
        task = env.unwrapped
        observed = list(task.camera_views(64))
        names = observed + [c for c in task.graph_cameras if c not in observed]
        plain = np.concatenate(list(task.camera_views(64, tuple(names)).values()), axis=1)
        picture = views_with_boxes(env, 64)
        assert picture.shape == plain.shape == (64, 64 * panels, 3)
        drawn = [bool((picture[:, 64 * i : 64 * (i + 1)] != plain[:, 64 * i : 64 * (i + 1)]).any()) for i in range(panels)]
        assert drawn == [name in task.graph_cameras for name in names]  # boxes on the graph's views only
        env.close()


# ---------------------------------------------------------------- bad input
def test_bad_actions_give_clear_errors():
    env = gym.make("GraphIRL/XArmPush-v0", obs_mode="state")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step(np.zeros(3, dtype=np.float32))
    # Out-of-range actions are clipped, as documented: same result as the bound.
    env.reset(seed=0)
    big = env.step(np.array([5.0, -5.0], dtype=np.float32))[0]
    env.reset(seed=0)
    bound = env.step(np.array([1.0, -1.0], dtype=np.float32))[0]
    np.testing.assert_array_equal(big, bound)


def test_step_before_reset_is_an_error():
    env = graphirl_envs.xarm.reach.XArmReachEnv(obs_mode="state", render_mode="rgb_array")
    with pytest.raises(gym.error.ResetNeeded, match=r"step\(\) called before reset\(\)"):
        env.step(np.zeros(2, dtype=np.float32))
    with pytest.raises(gym.error.ResetNeeded, match=r"render\(\) called before reset\(\)"):  # as SweepToTopEnv
        env.render()
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert graphirl_envs.xarm.reach.XArmReachEnv(obs_mode="state").render() is None
    with pytest.raises(gym.error.ResetNeeded):
        gym.make("GraphIRL/XArmReach-v0").step(np.zeros(2, dtype=np.float32))
    # The scene's pose before any reset is no episode's: no boxes or pictures of it either.
    for call in (env.node_boxes, env.camera_views):
        with pytest.raises(gym.error.ResetNeeded, match=r"reset\(\) first"):
            call()


def test_an_env_closed_refuses_to_step_or_render_until_reset():
    env = graphirl_envs.xarm.reach.XArmReachEnv(obs_mode="state", render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    env.close()
    env.close()  # twice is fine
    for call in (lambda: env.step(np.zeros(2, dtype=np.float32)), env.render, env.node_boxes, env.camera_views):
        with pytest.raises(gym.error.ResetNeeded, match=r"called after close\(\): call reset\(\) first"):
            call()
    assert env._renderers == {}  # no GL context made for nothing to close
    env.reset(seed=0)
    assert env.render().shape == (480, 480, 3)
    env.step(np.zeros(2, dtype=np.float32))
    env.close()


@pytest.mark.parametrize("env_id", XARM_IDS)
def test_positions_after_a_step_are_those_of_the_new_joint_state(env_id):
    """mj_step leaves poses one substep behind qpos; the env brings them up to date."""
    env = gym.make(env_id, obs_mode="state")
    env.reset(seed=2)
    task = env.unwrapped
    for _ in range(3):
        env.step(np.ones(env.action_space.shape, dtype=np.float32))
    fresh = mujoco.MjData(task.model)
    fresh.qpos[:], fresh.mocap_pos[:], fresh.mocap_quat[:] = task.data.qpos, task.data.mocap_pos, task.data.mocap_quat
    mujoco.mj_forward(task.model, fresh)
    np.testing.assert_array_equal(task.data.xpos, fresh.xpos)
    np.testing.assert_array_equal(task.data.site_xpos, fresh.site_xpos)
    np.testing.assert_allclose(task.data.cam_xpos, fresh.cam_xpos, atol=1e-12)


def test_a_cube_pushed_off_the_table_rests_on_the_floor():
    env = gym.make("GraphIRL/XArmPush-v0", obs_mode="state")
    env.reset(seed=0)
    task = env.unwrapped
    q = task._cube_qpos
    task.data.qpos[q : q + 3] = [2.2, 0.3, 0.4]  # beyond the table's far edge, in the air
    mujoco.mj_forward(task.model, task.data)
    for _ in range(25):
        obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert task.cube_position()[2] == pytest.approx(graphirl_envs.xarm.push.CUBE_HALF, abs=0.005)
    assert np.abs(obs).max() < 10.0


def test_reset_refuses_options_instead_of_ignoring_them():
    env = graphirl_envs.xarm.reach.XArmReachEnv(obs_mode="state")
    with pytest.raises(ValueError, match=r"takes no options, got \['goal'\]"):
        env.reset(seed=0, options={"goal": [1.4, 0.3]})
    env.reset(seed=0, options={})  # empty options are no options


def test_camera_views_refuses_unknown_cameras_and_sizes():
    env = graphirl_envs.xarm.peg_in_box.XArmPegInBoxEnv(obs_mode="state")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"unknown cameras \['nope'\]; scene_peg_in_box.xml has \[.*'side'"):
        env.camera_views(32, cameras=("nope",))
    with pytest.raises(ValueError, match=r"not the string 'side'"):
        env.camera_views(32, cameras="side")
    with pytest.raises(ValueError, match="size must be an integer between 16 and 640, got 0"):
        env.camera_views(0)
    assert env.camera_views(32, cameras=("side",))["side"].shape == (32, 32, 3)
    env.close()


@pytest.mark.parametrize("kwargs, message", [
    ({"obs_mode": "pixels"}, "unknown obs_mode 'pixels'"),
    ({"render_mode": "human"}, "unknown render_mode 'human'"),
    ({"image_size": 0}, "image_size"),
])
def test_bad_constructor_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        graphirl_envs.xarm.reach.XArmReachEnv(**kwargs)


# ---------------------------------------------------------------- experts
@pytest.mark.parametrize("env_id, required", [
    ("GraphIRL/XArmReach-v0", 1.0),
    ("GraphIRL/XArmPush-v0", 1.0),
    ("GraphIRL/XArmPegInBox-v0", 1.0),
])
def test_scripted_expert_success_over_100_seeded_episodes(env_id, required):
    env = gym.make(env_id, obs_mode="state")
    expert = EXPERTS[type(env.unwrapped)](env)
    successes = []
    for seed in range(100):
        env.reset(seed=seed)
        expert.reset()
        truncated = False
        while not truncated:
            _, _, _, truncated, info = env.step(expert.act())
        successes.append(info["episode_success"])
    assert np.mean(successes) >= required


def run_push_expert(seed: int, clear_paths: bool) -> bool:
    env = gym.make("GraphIRL/XArmPush-v0", obs_mode="state")
    expert = EXPERTS[type(env.unwrapped)](env)
    expert.clear_paths = clear_paths
    env.reset(seed=seed)
    truncated = False
    while not truncated:
        _, _, _, truncated, info = env.step(expert.act())
    return info["episode_success"]


@pytest.mark.parametrize("seed", [80, 178, 250])
def test_push_expert_goes_around_the_cube_instead_of_through_it(seed):
    """Starts where the straight way behind the cube clips it and shoves it into the
    workspace edge: the old straight-line expert fails them, the planned one not."""
    assert not run_push_expert(seed, clear_paths=False)
    assert run_push_expert(seed, clear_paths=True)


@pytest.mark.parametrize("noise_scale", [float("nan"), -1.0, float("inf")])
def test_expert_refuses_a_noise_scale_it_could_not_apply(noise_scale):
    from graphirl_envs.experts import make_expert

    with pytest.raises(ValueError, match="noise_scale must be a finite non-negative number"):
        make_expert(gym.make("GraphIRL/XArmPush-v0", obs_mode="state"), noise_scale=noise_scale)


# ---------------------------------------------------------------- vector envs
def test_async_vector_env_renders_in_forked_workers():
    """Renderers are created lazily in the worker: forking never copies a GL context."""
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent(
        """
        import gymnasium as gym, numpy as np, graphirl_envs
        env = gym.make("GraphIRL/XArmReach-v0")
        assert not env.unwrapped._renderers, "constructing an env must not create a GL context"
        vec = gym.make_vec("GraphIRL/XArmReach-v0", num_envs=2, vectorization_mode="async",
                           vector_kwargs={"context": "fork"})
        obs, _ = vec.reset(seed=0)
        for _ in range(3):
            obs, *_ = vec.step(vec.action_space.sample())
        assert obs["third_person"].shape == (2, 84, 84, 3)
        assert not np.array_equal(obs["boxes"][0], obs["boxes"][1])
        vec.close()
        print("ok")
        """
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith("ok")


def test_forked_workers_of_a_process_that_rendered_fail_clearly_instead_of_hanging():
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent(
        """
        import gymnasium as gym, graphirl_envs
        env = gym.make("GraphIRL/XArmReach-v0", image_size=32)
        env.reset(seed=0)  # this process now holds a GL context
        vec = gym.make_vec("GraphIRL/XArmReach-v0", num_envs=2, vectorization_mode="async", image_size=32,
                           vector_kwargs={"context": "fork"})
        try:
            vec.reset(seed=0)
        except RuntimeError as exc:
            assert "forkserver" in str(exc), exc
            print("refused")
        vec.close()
        vec = gym.make_vec("GraphIRL/XArmReach-v0", num_envs=2, vectorization_mode="async", image_size=32,
                           vector_kwargs={"context": "forkserver"})
        obs, _ = vec.reset(seed=0)
        assert obs["third_person"].shape == (2, 32, 32, 3)
        vec.close()
        print("ok")
        """
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["refused", "ok"]


def test_rendering_after_mujoco_was_imported_first_says_what_to_do():
    import os
    import subprocess
    import sys

    script = (
        "import mujoco, graphirl_envs, gymnasium as gym\n"
        "env = gym.make('GraphIRL/XArmReach-v0', image_size=32)\n"
        "try:\n    env.reset(seed=0)\nexcept RuntimeError as exc:\n    print(exc)\n"
    )
    headless = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "PYOPENGL_PLATFORM")}
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, env=headless)
    assert result.returncode == 0, result.stderr
    assert "import graphirl_envs before mujoco, or set MUJOCO_GL" in result.stdout


def test_rollout_command_writes_video_picture_and_summary(tmp_path):
    import json

    from graphirl_envs.cli import main

    main(["rollout", "--env-id", "GraphIRL/XArmReach-v0", "--out", str(tmp_path), "--picture-size", "96"])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success"] and summary["picture_step"] == 16
    picture = cv2.imread(str(tmp_path / "views.png"))
    assert picture.shape[0] == 96 and picture.shape[1] >= 2 * 96
    import av

    with av.open(str(tmp_path / "episode.mp4")) as video:  # H.264: browsers and notebooks play it
        assert video.streams.video[0].codec_context.name == "h264"
        assert sum(1 for _ in video.decode(video=0)) == summary["steps"] + 1


@pytest.mark.parametrize("option, value, message", [
    ("--picture-size", "0", "--picture-size: must be from 1 to 4096, got 0"),
    ("--seed", "-1", "--seed: must be from 0 to"),
    ("--seed", "two", "--seed: expected an integer, got 'two'"),
])
def test_rollout_command_refuses_bad_numbers_before_writing_anything(tmp_path, capsys, option, value, message):
    from graphirl_envs.cli import main

    with pytest.raises(SystemExit):
        main(["rollout", "--env-id", "GraphIRL/XArmReach-v0", "--out", str(tmp_path / "out"), option, value])
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_rollout_command_refuses_other_envs_and_an_out_that_is_a_file(tmp_path, capsys):
    from graphirl_envs.cli import main

    (tmp_path / "a_file").write_text("")
    for argv, message in [(["--env-id", "CartPole-v1"], "--env-id must be one of this package's envs (GraphIRL/...)"),
                          (["--env", "CartPole-v1", "--env-id", "GraphIRL/XArmReach-v0"],
                           "--env is the old spelling of --env-id: give one of them"),
                          (["--out", str(tmp_path / "a_file")], "--out: ")]:
        with pytest.raises(SystemExit):
            main(["rollout", *argv])
        assert message in capsys.readouterr().err


def test_rollout_picture_size_is_the_envs_to_check(tmp_path, capsys):
    from graphirl_envs.cli import main

    for env_id, size, message in [
        ("GraphIRL/XArmReach-v0", "1000", "error: size must be an integer between 16 and 640, got 1000"),
        ("GraphIRL/Nope-v0", "12", "error: Environment `Nope` doesn't exist"),
    ]:
        with pytest.raises(SystemExit):
            main(["rollout", "--env-id", env_id, "--out", str(tmp_path / "x"), "--picture-size", size])
        assert message in capsys.readouterr().err
        assert not (tmp_path / "x").exists()
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "summary.json").write_text("an earlier rollout's")
    capsys.readouterr()
    # The old spelling of --env-id still works, with a warning.
    main(["rollout", "--env", "GraphIRL/SweepToTop-LongStick-Standard-v0", "--out", str(out), "--picture-size", "12"])
    assert "--env is deprecated, write --env-id" in capsys.readouterr().err
    assert cv2.imread(str(out / "views.png")).shape[0] == 12  # SweepToTop draws from 8 pixels
    assert "an earlier" not in (out / "summary.json").read_text()
