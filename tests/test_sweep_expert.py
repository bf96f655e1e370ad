"""The scripted SweepToTop experts: API, noise, task progress and success rates."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import graphirl_envs
from graphirl_envs.sweep.expert import (SweepToTopExpert, narrowest_extent, plan_groups, swing_heading,
                                        turn_rate_towards)

EMBODIMENTS = graphirl_envs.SWEEP_EMBODIMENTS
VARIANTS = graphirl_envs.SWEEP_VARIANTS
TARGET_SCORE = {"Standard": 0.9, "Diverse": 0.8}


def run_episode(env: gym.Env, expert: SweepToTopExpert, seed: int) -> tuple[list[float], list[np.ndarray], list]:
    """Rewards, actions and block heights of one expert episode."""
    env.reset(seed=seed)
    expert.reset()
    world = env.unwrapped.world
    rewards, actions, heights = [], [], [[y for _, y in world.block_positions()]]
    done = False
    while not done:
        action = expert.act()
        actions.append(action)
        _, reward, terminated, truncated, _ = env.step(action)
        rewards.append(reward)
        heights.append([y for _, y in world.block_positions()])
        done = terminated or truncated
    return rewards, actions, heights


def test_plan_groups_fits_a_row_to_the_pushing_face():
    xs = [0.64, -0.8, -0.32]
    assert plan_groups(xs, face_half_width=0.745, start_x=0.0) == [[1, 2, 0]]
    pairs = plan_groups(xs, face_half_width=0.245, start_x=0.0)
    assert sorted(map(sorted, pairs)) == [[0], [1, 2]]
    singles = plan_groups(xs, face_half_width=0.1, start_x=0.0)
    assert sorted(i for g in singles for i in g) == [0, 1, 2] and all(len(g) == 1 for g in singles)
    # A sweep in x order, never doubling back across the row.
    order = [xs[g[0]] for g in singles]
    assert order in (sorted(xs), sorted(xs, reverse=True))


def test_controller_helpers():
    assert turn_rate_towards(1.0, 0.0, max_angular_acceleration=1e3) == pytest.approx(2.5)
    assert turn_rate_towards(-0.1, 0.0, max_angular_acceleration=1e3) == pytest.approx(-0.8)
    # A heavy robot turns no faster than it can stop.
    assert turn_rate_towards(0.4, 0.0, max_angular_acceleration=5.0) == pytest.approx(2.0)
    assert swing_heading(0.0, 1.0, lean_limit=0.8) == 0.8
    assert swing_heading(0.5, 0.45, lean_limit=0.8) == pytest.approx(-0.15)


@pytest.mark.parametrize("embodiment", EMBODIMENTS)
def test_expert_actions_are_valid_for_the_action_space(embodiment):
    env = gym.make(f"GraphIRL/SweepToTop-{embodiment}-Diverse-v0", obs_mode="state")
    _, actions, _ = run_episode(env, SweepToTopExpert(env, noise_scale=0.3, seed=0), seed=0)
    for action in actions:
        assert action.dtype == np.float32 and env.action_space.contains(action)


def test_expert_needs_a_reset_after_every_env_reset():
    env = gym.make("GraphIRL/SweepToTop-ShortStick-Standard-v0", obs_mode="state")
    expert = SweepToTopExpert(env)
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        expert.act()
    expert.reset()
    expert.act()
    env.reset(seed=1)
    with pytest.raises(RuntimeError, match="reset"):
        expert.act()


@pytest.mark.parametrize("noise_scale", [-0.1, float("nan")])
def test_expert_rejects_bad_noise(noise_scale):
    env = gym.make("GraphIRL/SweepToTop-Gripper-Standard-v0", obs_mode="state")
    with pytest.raises(ValueError, match="noise_scale"):
        SweepToTopExpert(env, noise_scale=noise_scale)


def test_expert_noise_is_seeded():
    env = gym.make("GraphIRL/SweepToTop-Gripper-Standard-v0", obs_mode="state")
    runs = [run_episode(env, SweepToTopExpert(env, noise_scale=0.2, seed=s), seed=3)[1] for s in (1, 1, 2)]
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))
    assert not np.array_equal(np.array(runs[0][:20]), np.array(runs[2][:20]))
    clean = run_episode(env, SweepToTopExpert(env), seed=3)[1]
    assert not np.array_equal(np.array(runs[0][:20]), np.array(clean[:20]))


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("embodiment", EMBODIMENTS)
def test_expert_makes_steady_progress(embodiment, variant):
    """Demonstrations must look like task progress: blocks rise into the goal group by
    group, and the episode ends with every block that got in still in."""
    env = gym.make(f"GraphIRL/SweepToTop-{embodiment}-{variant}-v0", obs_mode="state")
    expert = SweepToTopExpert(env)
    finals = []
    for seed in (0, 1):
        rewards, _, heights = run_episode(env, expert, seed)
        assert rewards[-1] == max(rewards), rewards
        heights = np.array(heights)
        assert heights[-1].mean() > heights[0].mean() + 0.3
        # Heights rise in stages: never far below the best mean height reached so far.
        assert np.all(heights.mean(axis=1) > np.maximum.accumulate(heights.mean(axis=1)) - 0.1)
        finals.append(rewards[-1])
    assert np.mean(finals) >= 2 / 3


def test_narrowest_extent_of_outlines():
    square = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]])
    turned = square @ np.array([[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5), np.cos(0.5)]])
    assert narrowest_extent(turned) == pytest.approx(0.2, abs=1e-4)
    assert narrowest_extent(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.3]])) == pytest.approx(0.3 / np.hypot(1, 0.3), rel=1e-3)


@pytest.mark.parametrize("embodiment, seed, fix, before, after", [
    # A block wedged in the Gripper's cup came back out with its retreat; the expert
    # then idled for the last 60 steps.
    ("Gripper", 31, "repush_cupped", 0.0, 1 / 3),
    # A star too tall for the band (narrowest 0.35) took every push of the episode.
    ("ShortStick", 154, "tall_blocks_last", 0.0, 2 / 3),
])
def test_expert_fixes_that_the_demonstration_generator_leaves_off(embodiment, seed, fix, before, after):
    env = gym.make(f"GraphIRL/SweepToTop-{embodiment}-Diverse-v0", obs_mode="state")
    finals = {}
    for on in (False, True):
        expert = SweepToTopExpert(env)
        setattr(expert, fix, on)
        if not on:
            assert not getattr(SweepToTopExpert.as_recorded(env), fix)
        rewards, _, _ = run_episode(env, expert, seed)
        finals[on] = rewards[-1]
    assert finals[False] == pytest.approx(before) and finals[True] >= after - 1e-9, finals


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("embodiment", EMBODIMENTS)
def test_expert_success_over_100_seeded_episodes(embodiment, variant):
    env = gym.make(f"GraphIRL/SweepToTop-{embodiment}-{variant}-v0", obs_mode="state")
    expert = SweepToTopExpert(env)
    finals, lost_blocks = [], 0
    for seed in range(100):
        rewards, _, _ = run_episode(env, expert, seed)
        finals.append(rewards[-1])
        lost_blocks += rewards[-1] < max(rewards)
    assert np.mean(finals) >= TARGET_SCORE[variant], np.mean(finals)
    # A block that barely fits between the band's edge and the wall can settle back out
    # once the robot lets go; that must stay rare.
    assert lost_blocks <= 3, lost_blocks
