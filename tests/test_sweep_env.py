"""SweepToTop environments: API conformance, determinism, physics, variants, boxes."""

from __future__ import annotations

import copy
import itertools
import math
import pickle
import warnings
from collections import Counter

import cv2
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env as gymnasium_check_env

import graphirl_envs
from graphirl_envs.geometry import box_iou, mask_to_box
from graphirl_envs.sweep import render as sweep_render
from graphirl_envs.sweep.render import COLOURS, world_box_to_normalised
from graphirl_envs.sweep.sweep_to_top import NODE_NAMES, WALL_SINK_ALLOWANCE, SweepToTopEnv
from graphirl_envs.sweep.physics import SUBSTEP_SECONDS
from graphirl_envs.sweep.robot import ROBOT_TURN_MAX_FORCE
from graphirl_envs.sweep.shapes import BLOCK_SHAPES
from graphirl_envs.sweep.world import (
    ARENA_HALF_WIDTH,
    BLOCK_COLOURS,
    BLOCK_SLOTS_X,
    BlockSpec,
    GOAL_BAND,
    SweepWorld,
    goal_fraction,
)
from graphirl_envs.sweep.robot import EMBODIMENTS as SWEEP_EMBODIMENTS

EMBODIMENTS = graphirl_envs.SWEEP_EMBODIMENTS
VARIANTS = graphirl_envs.SWEEP_VARIANTS
ENV_IDS = [f"GraphIRL/SweepToTop-{e}-{v}-v0" for e in EMBODIMENTS for v in VARIANTS]


def random_actions(env: gym.Env, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32) for _ in range(count)]


def assert_same_observation(a, b) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    else:
        np.testing.assert_array_equal(a, b)


# --- registration and API conformance ----------------------------------------------


def test_all_eight_ids_are_registered_with_their_episode_lengths():
    registered = sorted(i for i in gym.registry if i.startswith("GraphIRL/SweepToTop-") and "-GraphIRL-" not in i)
    assert registered == sorted(f"GraphIRL/SweepToTop-{e}-{v}-v0" for e in ("Gripper", "ShortStick", "MediumStick",
                                                                           "LongStick") for v in ("Standard", "Diverse"))
    for env_id in ENV_IDS:
        spec = gym.spec(env_id)
        expected = 50 if "LongStick" in env_id else 100
        assert spec.max_episode_steps == expected, env_id
        assert spec.entry_point == "graphirl_envs.sweep.sweep_to_top:SweepToTopEnv"


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("obs_mode", ["multiview", "state"])
def test_gymnasium_check_env(env_id, obs_mode):
    env = gym.make(env_id, obs_mode=obs_mode, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gymnasium_check_env(env.unwrapped)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("obs_mode", ["multiview", "state"])
def test_stable_baselines3_check_env(env_id, obs_mode):
    import torch
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    torch.set_num_threads(1)

    env = gym.make(env_id, obs_mode=obs_mode)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env, warn=True)
    messages = [str(w.message) for w in caught]
    # The (N, 4) box array is part of the package-wide observation contract; SB3 only
    # recommends flattening it. Anything else is a real problem.
    unexpected = [m for m in messages if "observation boxes has an unconventional shape" not in m]
    assert not unexpected, unexpected


@pytest.mark.parametrize("variant,dims", [("Standard", 16), ("Diverse", 17)])
def test_state_mode_is_a_bounded_vector_and_renders_nothing(variant, dims, monkeypatch):
    def fail(*args, **kwargs):
        raise AssertionError("state mode must not render")

    monkeypatch.setattr(sweep_render.SceneDrawing, "render", fail)
    monkeypatch.setattr(sweep_render.SceneDrawing, "__init__", fail)
    env = gym.make(f"GraphIRL/SweepToTop-ShortStick-{variant}-v0", obs_mode="state")
    obs, info = env.reset(seed=0)
    assert env.observation_space.shape == (dims,) and obs.shape == (dims,) and obs.dtype == np.float32
    for action in random_actions(env, 30, seed=1):
        obs, *_ = env.step(action)
        assert env.observation_space.contains(obs)


def test_multiview_observation_layout_and_image_size():
    env = gym.make("GraphIRL/SweepToTop-Gripper-Standard-v0", image_size=64)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"allocentric", "egocentric", "boxes", "state"}
    for key in ("allocentric", "egocentric"):
        assert obs[key].shape == (64, 64, 3) and obs[key].dtype == np.uint8
    assert obs["boxes"].shape == (5, 4) and obs["boxes"].dtype == np.float32
    assert obs["state"].shape == (16,)
    np.testing.assert_array_equal(obs["boxes"], info["boxes"])
    assert env.observation_space.contains(obs)


def test_render_gives_a_larger_allocentric_frame():
    env = gym.make("GraphIRL/SweepToTop-MediumStick-Diverse-v0", render_mode="rgb_array", render_size=200)
    obs, _ = env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (200, 200, 3) and frame.dtype == np.uint8
    # The same scene as the allocentric observation, at another resolution.
    small = cv2.resize(frame, (84, 84), interpolation=cv2.INTER_AREA)
    assert np.abs(small.astype(int) - obs["allocentric"].astype(int)).mean() < 8.0


def test_render_without_render_mode_warns_and_returns_none():
    env = SweepToTopEnv("ShortStick")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


# --- bad input ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"embodiment": "Tripod"}, "embodiment 'Tripod'"),
        ({"variant": "Fancy"}, "variant 'Fancy'"),
        ({"obs_mode": "pixels"}, "obs_mode 'pixels'"),
        ({"render_mode": "human"}, "render_mode 'human'"),
        ({"image_size": 0}, "image_size"),
        ({"render_size": 12.5}, "render_size"),
        ({"image_size": 10**6}, r"image_size must be an integer between 8 and 2048, got 1000000"),
    ],
)
def test_bad_constructor_arguments_name_the_problem(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SweepToTopEnv(**kwargs)


@pytest.mark.parametrize("override", [{"embodiment": "LongStick"}, {"variant": "Diverse"}])
def test_an_id_cannot_be_made_into_another_embodiment_or_variant(override):
    # It would run under the id's name and time limit (the LongStick's is 50 steps, not 100).
    env = gym.make("GraphIRL/SweepToTop-Gripper-Standard-v0", obs_mode="state", **override)
    with pytest.raises(ValueError, match="make that id instead"):
        env.reset(seed=0)
    gym.make("GraphIRL/SweepToTop-Gripper-Standard-v0", obs_mode="state", embodiment="Gripper").reset(seed=0)


def test_close_lets_the_simulator_go_and_reset_starts_again():
    import gc
    import weakref

    env = SweepToTopEnv("Gripper", obs_mode="multiview", image_size=16)
    obs, _ = env.reset(seed=0)
    space = weakref.ref(env.world.space)
    env.close()
    gc.collect()  # freed now, not at interpreter exit, where pymunk prints an error for each space
    assert space() is None
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(3, dtype=np.float32))
    again, _ = env.reset(seed=0)
    np.testing.assert_array_equal(again["boxes"], obs["boxes"])


def test_bad_actions_and_calls_out_of_order_raise_clear_errors():
    env = SweepToTopEnv("Gripper", obs_mode="state")
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ResetNeeded):
        env.node_boxes()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.zeros(2, dtype=np.float32))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.1, np.nan, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.inf, 0.0, 0.0]))
    env.step(np.zeros(3, dtype=np.float32))
    state = env.np_random.bit_generator.state
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=5, options={"layout": "mine"})
    assert env.np_random.bit_generator.state == state  # a refused reset does not reseed
    with pytest.raises(ValueError, match="size must be an integer between 8 and 2048, got 0"):
        env.camera_views(0)


def test_an_env_closed_refuses_to_step_or_render_until_reset():
    env = SweepToTopEnv("Gripper", obs_mode="state", render_mode="rgb_array")
    env.reset(seed=0)
    env.close()
    env.close()  # twice is fine
    for call in (lambda: env.step(np.zeros(3, dtype=np.float32)), env.render, env.node_boxes, env.camera_views):
        with pytest.raises(ResetNeeded, match=r"called after close\(\): call reset\(\) first"):
            call()
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.float32))
    assert env.render().shape == (384, 384, 3)
    env.close()


def test_out_of_range_actions_are_clipped():
    a = SweepToTopEnv("ShortStick", obs_mode="state")
    b = SweepToTopEnv("ShortStick", obs_mode="state")
    a.reset(seed=4)
    b.reset(seed=4)
    for _ in range(5):
        obs_a, *_ = a.step(np.array([7.0, -3.0]))
        obs_b, *_ = b.step(np.array([1.0, -1.0], dtype=np.float32))
        np.testing.assert_array_equal(obs_a, obs_b)


# --- determinism, pickling, memory -----------------------------------------------------


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_trajectory(env_id):
    a, b = gym.make(env_id), gym.make(env_id)
    obs_a, info_a = a.reset(seed=11)
    obs_b, info_b = b.reset(seed=11)
    assert_same_observation(obs_a, obs_b)
    for action in random_actions(a, 50, seed=2):
        step_a, step_b = a.step(action), b.step(action)
        assert_same_observation(step_a[0], step_b[0])
        assert step_a[1:4] == step_b[1:4]
        np.testing.assert_array_equal(step_a[4]["boxes"], step_b[4]["boxes"])


def test_reset_randomises_the_layout():
    env = gym.make("GraphIRL/SweepToTop-ShortStick-Standard-v0", obs_mode="state")
    starts = {tuple(np.round(env.reset(seed=seed)[0][2:8], 5)) for seed in range(10)}
    assert len(starts) >= 8


def test_reset_after_a_different_history_gives_the_same_episode():
    env = gym.make("GraphIRL/SweepToTop-Gripper-Diverse-v0", obs_mode="state")
    env.reset(seed=5)
    for action in random_actions(env, 30, seed=3):
        env.step(action)
    first = [env.reset(seed=9)[0]] + [env.step(a)[0] for a in random_actions(env, 20, seed=4)]
    second = [env.reset(seed=9)[0]] + [env.step(a)[0] for a in random_actions(env, 20, seed=4)]
    for x, y in zip(first, second):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("embodiment", EMBODIMENTS)
def test_pickled_env_is_a_working_copy(embodiment):
    env = gym.make(f"GraphIRL/SweepToTop-{embodiment}-Diverse-v0")
    env.reset(seed=2)
    actions = random_actions(env, 80, seed=5)
    for action in actions[:30]:
        env.step(action)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.spec.id == env.spec.id
    boxes, visible = env.unwrapped.node_boxes()
    clone_boxes, clone_visible = clone.unwrapped.node_boxes()
    np.testing.assert_array_equal(boxes, clone_boxes)
    np.testing.assert_array_equal(visible, clone_visible)
    # The copy replays the episode (pymunk's own pickles drop the solver's warm start and
    # drift): it goes on exactly as the original, and so does its next unseeded reset.
    deep = copy.deepcopy(env)
    for action in actions[30:]:
        obs, reward, *_ = env.step(action)
        for twin in (clone, deep):
            twin_obs, twin_reward, *_ = twin.step(action)
            assert_same_observation(obs, twin_obs)
            assert twin_reward == reward
    assert_same_observation(env.reset()[0], clone.reset()[0])
    for action in actions[:10]:
        assert_same_observation(env.step(action)[0], clone.step(action)[0])


def test_copies_with_the_expert_a_shallow_copy_and_another_generator_type():
    from graphirl_envs.sweep.expert import SweepToTopExpert

    env = gym.make("GraphIRL/SweepToTop-Gripper-Diverse-v0", obs_mode="state")
    env.reset(seed=3)
    expert = SweepToTopExpert(env, seed=0)
    expert.reset()
    for _ in range(10):
        env.step(expert.act())
    twin_env, twin_expert = copy.deepcopy((env, expert))  # the expert follows the copied env's simulator
    alone = copy.deepcopy(expert)
    for _ in range(30):
        obs = env.step(expert.act())[0]
        np.testing.assert_array_equal(twin_env.step(twin_expert.act())[0], obs)
        np.testing.assert_array_equal(alone.env.step(alone.act())[0], obs)
    shallow = copy.copy(env.unwrapped)  # its own simulator, actions and generator: the original is unharmed
    for action in random_actions(env, 5, seed=1):
        shallow.step(action)
    np.testing.assert_array_equal(copy.deepcopy(env).unwrapped.world.robot_pose(), env.unwrapped.world.robot_pose())
    env.unwrapped.np_random = np.random.Generator(np.random.MT19937(0))  # another bit generator mid-episode
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(clone.reset()[0], env.reset()[0])


def test_copies_of_a_fresh_or_closed_env_need_a_reset_as_the_original_does():
    env = SweepToTopEnv("Gripper", obs_mode="state")
    for original in (env, (env.reset(seed=1), env.close(), env)[-1]):
        clone = pickle.loads(pickle.dumps(original))
        with pytest.raises(ResetNeeded):
            clone.step(np.zeros(3, dtype=np.float32))
        fresh = SweepToTopEnv("Gripper", obs_mode="state")
        np.testing.assert_array_equal(clone.reset(seed=3)[0], fresh.reset(seed=3)[0])


@pytest.mark.parametrize("obs_mode", ["multiview", "state"])
def test_observations_never_share_memory(obs_mode):
    env = gym.make("GraphIRL/SweepToTop-LongStick-Standard-v0", obs_mode=obs_mode)
    obs, info = env.reset(seed=0)
    history = [(obs, info)]
    for action in random_actions(env, 3, seed=0):
        obs, _, _, _, info = env.step(action)
        history.append((obs, info))
    arrays = []
    for obs, info in history:
        arrays += list(obs.values()) if isinstance(obs, dict) else [obs]
        arrays += [info["boxes"], info["boxes_visible"]]
    for i, x in enumerate(arrays):
        for y in arrays[i + 1 :]:
            assert not np.shares_memory(x, y)


# --- graph nodes, reward, success ------------------------------------------------------


@pytest.mark.parametrize("obs_mode", ["multiview", "state"])
def test_info_carries_boxes_success_and_score_at_reset_and_every_step(obs_mode):
    env = gym.make("GraphIRL/SweepToTop-Gripper-Diverse-v0", obs_mode=obs_mode)
    assert env.unwrapped.node_names == NODE_NAMES == ("robot", "block_0", "block_1", "block_2", "goal")
    obs, info = env.reset(seed=1)
    infos = [info] + [env.step(a)[4] for a in random_actions(env, 10, seed=1)]
    for info in infos:
        boxes, visible = info["boxes"], info["boxes_visible"]
        assert boxes.shape == (5, 4) and boxes.dtype == np.float32
        assert visible.shape == (5,) and visible.dtype == bool and visible.all()
        assert np.all((boxes >= 0) & (boxes <= 1))
        assert np.all(boxes[:, 2] > boxes[:, 0]) and np.all(boxes[:, 3] > boxes[:, 1])
        assert isinstance(info["is_success"], bool) and isinstance(info["eval_score"], float)
    node_boxes, node_visible = env.unwrapped.node_boxes()
    np.testing.assert_array_equal(node_boxes, infos[-1]["boxes"])
    np.testing.assert_array_equal(node_visible, infos[-1]["boxes_visible"])
    # The goal node is the band's visible part: the full width, down to y = 0.76.
    np.testing.assert_allclose(infos[-1]["boxes"][4], [0.0, 0.0, 1.0, (1.1 - 0.76) / 2.2], atol=1e-6)


def _place_blocks(env: gym.Env, ys: list[float]) -> None:
    """Move the three blocks to the given heights (x unchanged), at rest."""
    world = env.unwrapped.world
    for body, y in zip(world.block_bodies, ys):
        body.position = (body.position.x, y)
        body.velocity = (0.0, 0.0)


@pytest.mark.parametrize(
    "ys,fraction",
    [([0.0, 0.0, 0.0], 0.0), ([0.95, 0.0, 0.0], 1 / 3), ([0.95, 0.0, 0.95], 2 / 3), ([0.95, 0.9, 0.95], 1.0)],
)
def test_reward_is_the_fraction_of_blocks_inside_the_goal(ys, fraction):
    env = gym.make("GraphIRL/SweepToTop-ShortStick-Standard-v0", obs_mode="state")
    env.reset(seed=0)
    _place_blocks(env, ys)
    _, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
    assert isinstance(reward, float) and reward == pytest.approx(fraction)
    assert info["eval_score"] == reward
    assert info["is_success"] is (fraction == 1.0)
    assert terminated is False and truncated is False


def test_a_block_straddling_the_goal_edge_does_not_count():
    env = gym.make("GraphIRL/SweepToTop-ShortStick-Standard-v0", obs_mode="state")
    env.reset(seed=0)
    half_side = math.sqrt(math.pi) * 0.12 / 2
    _place_blocks(env, [GOAL_BAND[1] + half_side - 0.01, GOAL_BAND[1] + half_side + 0.01, 0.0])
    _, reward, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert reward == pytest.approx(1 / 3)


def test_time_limit_truncates_and_nothing_terminates():
    env = gym.make("GraphIRL/SweepToTop-LongStick-Diverse-v0", obs_mode="state")
    env.reset(seed=0)
    for step in range(1, 51):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert terminated is False
        assert truncated is (step == 50)


# --- physics sanity --------------------------------------------------------------------


# The four layouts a Standard reset can draw, and the one of them whose blocks sit so
# far to one side of the LongStick (its centre is at x = 0) that their drag turns it.
STANDARD_LAYOUTS = list(itertools.combinations(BLOCK_SLOTS_X, 3))
OFF_CENTRE_LAYOUT = (-0.8, -0.32, 0.16)
FULL_AHEAD = np.array([1.0, 0.0], dtype=np.float32)


def test_long_stick_driving_straight_ahead_fills_the_goal_except_from_the_off_centre_layout():
    """Full speed ahead for 20 steps from Standard resets: the row is swept into the
    band in 14 steps (1.31 units at 0.8 units/s after a short spin-up) from three of
    the four layouts; from the fourth the stick yaws and spills blocks (see the next
    test for why)."""
    env = gym.make("GraphIRL/SweepToTop-LongStick-Standard-v0", obs_mode="state")
    drives = Counter()
    for seed in range(24):
        env.reset(seed=seed)
        world = env.unwrapped.world
        layout = tuple(sorted(spec.x for spec in world.blocks))
        assert layout in STANDARD_LAYOUTS
        drives[layout] += 1
        rewards = [env.step(FULL_AHEAD)[1] for _ in range(20)]
        heading = world.robot_pose()[2]
        if layout == OFF_CENTRE_LAYOUT:
            assert rewards[-1] < 1.0 and abs(heading) > 0.1, (seed, rewards[-1], heading)
        else:
            assert rewards[-1] == 1.0 and rewards.index(1.0) + 1 <= 15, (seed, rewards)
            assert abs(heading) < 0.02, (seed, heading)
    assert all(drives[layout] >= 3 for layout in STANDARD_LAYOUTS), drives


@pytest.mark.parametrize("layout", STANDARD_LAYOUTS)
def test_long_stick_yaws_only_where_the_drag_torque_exceeds_its_steering_force(layout):
    """The steering gear joint can hold at most ROBOT_TURN_MAX_FORCE (1) of torque, and
    the drive pivot acts at the robot's centre, so it adds none. Each pushed block's
    ground friction (1.5) acts at its lever arm: about 1.5 * |sum of slot x| in all.
    With the steering made unlimited, straight driving fills the goal from every
    layout, and the torque it must hold in the steady push is about 1.42 at the
    off-centre layout and at most 0.73 at the others."""
    world = SweepWorld(SWEEP_EMBODIMENTS["LongStick"], [BlockSpec("square", "red", 1.0, x, 0.2, 0.0) for x in layout])
    steer = world.robot.steer_joint
    assert steer.max_force == ROBOT_TURN_MAX_FORCE == 1.0
    steer.max_force = math.inf
    torques = []
    for _ in range(20):
        world.step([1.0, 0.0])
        torques.append(steer.impulse / SUBSTEP_SECONDS)  # over the step's last substep
    assert goal_fraction(world.block_bounds()) == 1.0 and abs(world.robot_pose()[2]) < 1e-3
    held = torques[10]  # all three blocks pushed at full speed (contact from step 8)
    if layout == OFF_CENTRE_LAYOUT:
        assert held == pytest.approx(1.42, abs=0.05) and held > 1.3 * ROBOT_TURN_MAX_FORCE
    else:
        assert held < 0.8 * ROBOT_TURN_MAX_FORCE


def test_robot_reaches_full_speed_in_a_few_steps_and_turns_at_the_saturated_rate():
    env = SweepToTopEnv("ShortStick", obs_mode="state")
    env.reset(seed=0)
    world = env.world
    speeds = []
    for _ in range(4):
        env.step(np.array([1.0, 0.0], dtype=np.float32))
        speeds.append(world.robot.body.velocity.length)
    assert speeds[0] < 0.8 and speeds[2] == pytest.approx(0.8, abs=0.01)
    start = world.robot_pose()[2]
    env.step(np.array([0.0, 1.0], dtype=np.float32))
    env.step(np.array([0.0, 1.0], dtype=np.float32))
    assert world.robot_pose()[2] - start == pytest.approx(2 * 2.5 * 0.125, rel=0.1)


def test_gripper_fingers_follow_the_third_action():
    env = SweepToTopEnv("Gripper", obs_mode="state")
    env.reset(seed=0)
    robot = env.world.robot
    assert robot.finger_opening() == pytest.approx(math.pi / 8, abs=1e-3)
    for _ in range(5):
        env.step(np.array([0.0, 0.0, 1.0], dtype=np.float32))
    assert robot.finger_opening() < 0.02
    for _ in range(5):
        env.step(np.array([0.0, 0.0, -1.0], dtype=np.float32))
    assert robot.finger_opening() == pytest.approx(math.pi / 8, abs=0.02)


def test_blocks_stop_when_no_longer_pushed():
    env = SweepToTopEnv("MediumStick", obs_mode="state")
    env.reset(seed=0)
    world = env.world
    for body in world.block_bodies:
        body.velocity = (0.5, 0.5)
    env.step(np.zeros(2, dtype=np.float32))
    assert max(body.velocity.length for body in world.block_bodies) < 1e-3


@pytest.mark.parametrize("embodiment", EMBODIMENTS)
def test_ten_thousand_random_steps_stay_finite_bounded_and_inside_the_arena(embodiment):
    env = gym.make(f"GraphIRL/SweepToTop-{embodiment}-Diverse-v0", obs_mode="state")
    rng = np.random.default_rng(7)
    # Random pulses of full throttle reach the walls and corners more often than
    # independent uniform actions, which mostly jitter in place.
    obs, _ = env.reset(seed=7)
    action = env.action_space.sample()
    # Squeezed by the robot, a light block can sink a few hundredths into a wall.
    inner = ARENA_HALF_WIDTH + WALL_SINK_ALLOWANCE
    for step in range(10_000):
        if step % 8 == 0:
            action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
            action[0] = np.sign(action[0])
        obs, reward, terminated, truncated, info = env.step(action)
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs), (step, obs)
        world = env.unwrapped.world
        for x0, y0, x1, y1 in world.block_bounds():
            assert -inner < x0 and x1 < inner and -inner < y0 and y1 < inner, step
        if terminated or truncated:
            obs, _ = env.reset()


# --- variants ------------------------------------------------------------------------


def _block_specs(env_id: str, resets: int):
    env = gym.make(env_id, obs_mode="state")
    specs = []
    for seed in range(resets):
        env.reset(seed=seed)
        specs.extend(env.unwrapped.world.blocks)
    return specs


def test_diverse_randomises_colour_shape_size_and_angle():
    specs = _block_specs("GraphIRL/SweepToTop-ShortStick-Diverse-v0", resets=200)
    n = len(specs)
    colours, shapes = Counter(s.colour for s in specs), Counter(s.shape for s in specs)
    assert set(colours) == set(BLOCK_COLOURS) and min(colours.values()) > 0.15 * n
    assert set(shapes) == set(BLOCK_SHAPES) and min(shapes.values()) > 0.10 * n
    scales = np.array([s.scale for s in specs])
    assert scales.min() >= 0.75 and scales.max() <= 1.25
    assert np.histogram(scales, bins=4, range=(0.75, 1.25))[0].min() > 0.15 * n
    angles = np.array([s.angle for s in specs])
    assert angles.min() >= 0 and angles.max() < 2 * math.pi
    assert np.histogram(angles, bins=4, range=(0, 2 * math.pi))[0].min() > 0.15 * n
    # Layout: one row per episode, three distinct slots.
    for first in range(0, n, 3):
        episode = specs[first : first + 3]
        assert len({s.y for s in episode}) == 1 and len({s.x for s in episode}) == 3


def test_diverse_state_carries_the_mean_block_size():
    env = gym.make("GraphIRL/SweepToTop-Gripper-Diverse-v0", obs_mode="state")
    obs, _ = env.reset(seed=3)
    specs = env.unwrapped.world.blocks
    assert obs[16] == pytest.approx(np.mean([s.scale for s in specs]), rel=1e-6)


def test_standard_only_randomises_positions():
    specs = _block_specs("GraphIRL/SweepToTop-MediumStick-Standard-v0", resets=60)
    assert {(s.shape, s.colour, s.scale, s.angle) for s in specs} == {("square", "red", 1.0, 0.0)}
    assert len({s.y for s in specs}) == 60
    assert {s.x for s in specs} == set(BLOCK_SLOTS_X)


def test_diverse_frames_show_the_drawn_colours():
    env = gym.make("GraphIRL/SweepToTop-ShortStick-Diverse-v0", image_size=160)
    seen = set()
    for seed in range(12):
        obs, _ = env.reset(seed=seed)
        pixels = obs["allocentric"].reshape(-1, 3).astype(int)
        for name in BLOCK_COLOURS:
            if (np.abs(pixels - COLOURS[name]).max(axis=1) <= 10).sum() >= 12:
                seen.add(name)
        drawn = {spec.colour for spec in env.unwrapped.world.blocks}
        assert drawn <= seen
    assert seen == set(BLOCK_COLOURS)


# --- boxes against pixels ------------------------------------------------------------


def colour_component_box(image: np.ndarray, colours: list[tuple[int, int, int]], seed_uv, tolerance: int = 40):
    """Box of the connected region of ``colours`` that contains the pixel at ``seed_uv``."""
    pixels = image.astype(np.int32)
    mask = np.zeros(image.shape[:2], dtype=bool)
    for colour in colours:
        mask |= np.abs(pixels - np.array(colour)).max(axis=-1) <= tolerance
    _, labels = cv2.connectedComponents(mask.astype(np.uint8))
    h, w = mask.shape
    row, col = min(int(seed_uv[1] * h), h - 1), min(int(seed_uv[0] * w), w - 1)
    if labels[row, col] == 0:
        return None
    return mask_to_box(labels == labels[row, col])


def block_and_robot_ious(env: gym.Env, info: dict, image: np.ndarray) -> tuple[list[float], float]:
    world: SweepWorld = env.unwrapped.world
    positions = world.block_positions()
    ious = []
    for i, spec in enumerate(world.blocks):
        # Same-coloured blocks that touch form one region; judge blocks on their own.
        crowded = any(
            j != i and world.blocks[j].colour == spec.colour and math.dist(positions[i], positions[j]) < 0.45
            for j in range(len(positions))
        )
        if crowded:
            continue
        centre = world_box_to_normalised((*positions[i], *positions[i]))[:2]
        box = colour_component_box(image, [COLOURS[spec.colour]], centre)
        ious.append(0.0 if box is None else float(box_iou(box, info["boxes"][1 + i])))
    x, y, _ = world.robot_pose()
    centre = world_box_to_normalised((x, y, x, y))[:2]
    robot_box = colour_component_box(image, [COLOURS["robot"], COLOURS["robot_marker"]], centre, tolerance=12)
    return ious, 0.0 if robot_box is None else float(box_iou(robot_box, info["boxes"][0]))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_boxes_match_the_rendered_pixels(env_id):
    from graphirl_envs.sweep.expert import SweepToTopExpert

    env = gym.make(env_id, obs_mode="state", render_mode="rgb_array", render_size=384)
    block_ious, robot_ious = [], []
    for seed in range(3):
        _, info = env.reset(seed=seed)
        expert = SweepToTopExpert(env)
        expert.reset()
        for step in range(45):
            if step % 15 == 0:
                ious, robot_iou = block_and_robot_ious(env, info, env.render())
                block_ious += ious
                robot_ious.append(robot_iou)
            _, _, _, _, info = env.step(expert.act())
    assert len(block_ious) >= 12
    assert min(block_ious) >= 0.8, block_ious
    assert min(robot_ious) >= 0.8, robot_ious


def test_boxes_match_the_pixels_of_small_observation_images_on_average():
    env = gym.make("GraphIRL/SweepToTop-Gripper-Diverse-v0", image_size=84)
    ious = []
    for seed in range(8):
        obs, info = env.reset(seed=seed)
        ious += block_and_robot_ious(env, info, obs["allocentric"])[0]
    # An 84-pixel frame puts only about nine pixels across a block.
    assert np.mean(ious) >= 0.75


def test_egocentric_view_follows_and_turns_with_the_robot():
    env = gym.make("GraphIRL/SweepToTop-ShortStick-Standard-v0", image_size=84)
    obs, _ = env.reset(seed=0)
    ego_start = obs["egocentric"]
    anchor = (int(0.85 * 84), 42)
    robot_colours = [np.array(COLOURS["robot"]), np.array(COLOURS["robot_marker"])]

    def is_robot(pixel):
        return min(np.abs(pixel.astype(int) - c).max() for c in robot_colours) <= 12

    assert is_robot(ego_start[anchor])
    for _ in range(6):
        obs, *_ = env.step(np.array([0.0, 1.0], dtype=np.float32))
    assert abs(env.unwrapped.world.robot_pose()[2]) > 1.0
    # The robot stays put in its own view while the world turns around it...
    assert is_robot(obs["egocentric"][anchor])
    assert np.abs(obs["egocentric"].astype(int) - ego_start.astype(int)).mean() > 5
    # ...and its box in the allocentric frame is where its pixels are.
    box = obs["boxes"][0]
    allo = obs["allocentric"]
    inside = allo[int(box[1] * 84) : int(math.ceil(box[3] * 84)), int(box[0] * 84) : int(math.ceil(box[2] * 84))]
    assert any(is_robot(p) for p in inside.reshape(-1, 3))


def test_camera_views_render_both_views_in_any_obs_mode():
    env = gym.make("GraphIRL/SweepToTop-LongStick-Diverse-v0", obs_mode="state")
    env.reset(seed=0)
    views = env.unwrapped.camera_views(48)
    assert list(views) == ["allocentric", "egocentric"]
    for image in views.values():
        assert image.shape == (48, 48, 3) and image.dtype == np.uint8
    assert not np.array_equal(views["allocentric"], views["egocentric"])


def test_works_in_a_vector_env():
    envs = gym.make_vec("GraphIRL/SweepToTop-Gripper-Diverse-v0", num_envs=2, vectorization_mode="sync")
    obs, info = envs.reset(seed=0)
    assert obs["allocentric"].shape == (2, 84, 84, 3) and obs["state"].shape == (2, 17)
    obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert reward.shape == (2,) and info["boxes"].shape == (2, 5, 4)
    envs.close()


def test_envs_left_open_at_exit_leave_no_pymunk_traceback():
    import subprocess
    import sys

    script = (
        "import copy, gymnasium as gym, graphirl_envs\n"
        "xarm = gym.make('GraphIRL/XArmReach-v0', obs_mode='state'); xarm.reset(seed=0)\n"
        "sweep = gym.make('GraphIRL/SweepToTop-Gripper-Standard-v0'); sweep.reset(seed=0)\n"
        "copied = copy.deepcopy(sweep); copied.step(copied.action_space.sample())\n"
        "print('exit')\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.split() == ["exit"], result.stderr
    assert "Exception ignored" not in result.stderr and "Traceback" not in result.stderr, result.stderr
