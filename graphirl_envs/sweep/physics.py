"""Simulation settings shared by SweepToTop's robot and world: the step and its
substeps, the solver, and the friction of walls, blocks and robot bodies."""

from __future__ import annotations

STEP_SECONDS = 0.125
SUBSTEPS = 10
SUBSTEP_SECONDS = STEP_SECONDS / SUBSTEPS
SOLVER_ITERATIONS = 10
COLLISION_SLOP = 0.01
SURFACE_FRICTION = 0.5  # walls, blocks and robot bodies (fingers are grippier)
