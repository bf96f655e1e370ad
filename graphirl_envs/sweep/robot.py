"""SweepToTop's robot: the four embodiments (a circular gripper with two fingers, or a
stick of one of three lengths), driven as a unicycle through a kinematic control body."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pymunk

from graphirl_envs.sweep.physics import STEP_SECONDS, SUBSTEP_SECONDS, SURFACE_FRICTION
from graphirl_envs.sweep.shapes import Part, block_outline, counter_clockwise, polygon_area

ROBOT_START = (0.0, -0.6)
ROBOT_MASS = 1.0
ROBOT_DRIVE_MAX_FORCE = 5.0
ROBOT_TURN_MAX_FORCE = 1.0
ROBOT_TURN_MAX_BIAS = 2.5
MAX_SPEED = 0.8  # forward speed command a0 is clipped to +-MAX_SPEED units/s
TURN_GAIN = 40.0  # turn rate command is TURN_GAIN * a1 rad/s ...
MAX_TURN_RATE = 2.5  # ... saturating here
STICK_THICKNESS = 0.10
GRIPPER_RADIUS = 0.2
FINGER_THICKNESS = 0.05
FINGER_UPPER_LENGTH = 0.22
FINGER_FOREARM_LENGTH = 0.14
FINGER_BEND = math.pi / 8  # the forearm is bent inward by this much
FINGER_HINGE = (0.09, 0.02)  # right finger's hinge on the body; the left one mirrors it
FINGER_MASS = 0.125
FINGER_FRICTION = 5.0
FINGER_MAX_FORCE = 4.0
FINGER_OPEN_ANGLE = math.pi / 8  # outward rotation of a fully open finger
FINGER_MAX_RATE = 1.0  # rad/s
FINGER_GAIN = 10.0  # 1/s: the finger servo's rate per radian of error (up to the max rate)
ROBOT_GROUP = 1  # collision group: the robot's parts never collide with each other
STRAIGHT_TURN_EPS = 1e-9  # rad per step below which the robot is driven in a straight line


@dataclass(frozen=True)
class Embodiment:
    """An embodiment's name, action size and body (a stick's length, or a gripper)."""

    name: str
    action_dim: int
    stick_length: float | None  # None: the circular gripper with two fingers

    @property
    def is_gripper(self) -> bool:
        return self.stick_length is None


EMBODIMENTS = {
    "Gripper": Embodiment("Gripper", 3, None),
    "ShortStick": Embodiment("ShortStick", 2, 0.30),
    "MediumStick": Embodiment("MediumStick", 2, 0.60),
    "LongStick": Embodiment("LongStick", 2, 1.60),
}


def finger_polygons(side: int) -> list[np.ndarray]:
    """A finger's upper arm and forearm in the finger's frame (hinge at the origin).

    ``side`` is +1 for the right finger, -1 for the left. The upper arm points along
    +y; the forearm continues from its tip, bent toward the other finger.
    """
    t, upper, fore = FINGER_THICKNESS, FINGER_UPPER_LENGTH, FINGER_FOREARM_LENGTH
    upper_arm = np.array([[-t / 2, 0.0], [t / 2, 0.0], [t / 2, upper], [-t / 2, upper]])
    # The forearm hinges on the upper arm's outer top corner, extending inward (-side).
    bend = side * FINGER_BEND  # positive angles turn counter-clockwise, i.e. toward -x
    c, s = math.cos(bend), math.sin(bend)
    rotation = np.array([[c, -s], [s, c]])
    forearm_local = np.array([[0.0, 0.0], [-side * t, 0.0], [-side * t, fore], [0.0, fore]])
    forearm = forearm_local @ rotation.T + np.array([side * t / 2, upper])
    return [upper_arm, counter_clockwise(forearm)]


class Robot:
    """A non-holonomic robot driven through a kinematic control body.

    The control body moves at the commanded speed along the robot's heading and turns
    at the commanded rate; a pivot joint and a gear joint of limited force drag the
    robot after it, so the robot accelerates, turns and pushes with bounded effort.

    The pivot joint (max_force 5, max_bias 0) matches velocities only: it holds the
    robot's centre to the velocity of its anchor on the control body, and acts at
    that centre, so it exerts no torque. The gear joint (max_force 1, i.e. at most 1
    unit of torque; max_bias 2.5) turns the robot with the control body and alone
    holds its heading. A push whose drag turns the robot harder than that makes it
    yaw: the LongStick driving straight at blocks in the slots -0.8, -0.32 and 0.16
    meets about 1.4 (each block's ground friction of 1.5 at its lever arm), so its
    left end lags and it turns counter-clockwise. These are X-MAGICAL's forces,
    absolute values (nothing in X-MAGICAL scales them by mass or size).
    """

    def __init__(self, space: pymunk.Space, embodiment: Embodiment):
        self.embodiment = embodiment
        self.body = pymunk.Body()
        self.body.position = ROBOT_START
        space.add(self.body)
        self.shapes: list[pymunk.Shape] = []
        self.parts: list[Part] = []
        if embodiment.is_gripper:
            base = pymunk.Circle(self.body, GRIPPER_RADIUS)
            outline = block_outline("circle", GRIPPER_RADIUS)
        else:
            half_length, half_thickness = embodiment.stick_length / 2, STICK_THICKNESS / 2
            outline = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * (half_length, half_thickness)
            base = pymunk.Poly(self.body, outline.tolist())
        base.mass = ROBOT_MASS
        self._add_shape(space, base, SURFACE_FRICTION)
        self.parts.append(Part(self.body, outline, "robot"))

        self.control_body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.control_body.position = ROBOT_START
        space.add(self.control_body)
        drive = pymunk.PivotJoint(self.control_body, self.body, (0, 0), (0, 0))
        drive.max_bias = 0.0  # a pure velocity servo: no pull back toward the control body
        drive.max_force = ROBOT_DRIVE_MAX_FORCE
        steer = pymunk.GearJoint(self.control_body, self.body, 0.0, 1.0)
        steer.error_bias = 0.0
        steer.max_bias = ROBOT_TURN_MAX_BIAS
        steer.max_force = ROBOT_TURN_MAX_FORCE
        space.add(drive, steer)
        # command() moves the drive's anchor (speed / turn rate) when it changes; the steering stays as set here.
        self.drive_joint = drive
        self.steer_joint = steer
        # What the control body was last set to, so that command() only sets what
        # changes (a kinematic body keeps its velocities; joints cannot change them).
        self._control_turn_rate = 0.0
        self._control_anchor_x = 0.0
        self._control_still = True  # control body's velocity is (0, 0)

        self._finger_target = FINGER_OPEN_ANGLE  # the servos' opening; they start open
        self.finger_bodies: list[pymunk.Body] = []
        self._finger_servos: list[pymunk.GearJoint] = []
        self._finger_sides: list[int] = []
        if embodiment.is_gripper:
            for side in (-1, 1):
                self._add_finger(space, side)
        self.parts.append(Part(self.body, _heading_marker(embodiment), "robot_marker"))

    def _add_shape(self, space: pymunk.Space, shape: pymunk.Shape, friction: float) -> None:
        shape.friction = friction
        shape.filter = pymunk.ShapeFilter(group=ROBOT_GROUP)
        space.add(shape)
        self.shapes.append(shape)

    def _add_finger(self, space: pymunk.Space, side: int) -> None:
        hinge = (side * FINGER_HINGE[0], FINGER_HINGE[1])
        finger = pymunk.Body()
        finger.position = self.body.local_to_world(hinge)
        # Left fingers open counter-clockwise (positive), right ones clockwise.
        open_angle = -side * FINGER_OPEN_ANGLE
        finger.angle = self.body.angle + open_angle
        space.add(finger)
        polygons = finger_polygons(side)
        total_area = sum(polygon_area(p) for p in polygons)
        for polygon in polygons:
            shape = pymunk.Poly(finger, polygon.tolist())
            shape.mass = FINGER_MASS * polygon_area(polygon) / total_area
            self._add_shape(space, shape, FINGER_FRICTION)
            self.parts.append(Part(finger, polygon, "robot"))

        hinge_joint = pymunk.PivotJoint(self.body, finger, hinge, (0, 0))
        hinge_joint.error_bias = 0.0
        limits = pymunk.RotaryLimitJoint(self.body, finger, min(0.0, open_angle), max(0.0, open_angle))
        limits.error_bias = 0.0
        # A gear joint whose phase is the target angle is a position servo; its error
        # bias is set so that it closes FINGER_GAIN of the error per second.
        servo = pymunk.GearJoint(self.body, finger, open_angle, 1.0)
        servo.error_bias = (1.0 - FINGER_GAIN * SUBSTEP_SECONDS) ** (1.0 / SUBSTEP_SECONDS)
        servo.max_bias = FINGER_MAX_RATE
        servo.max_force = FINGER_MAX_FORCE
        space.add(hinge_joint, limits, servo)
        self.finger_bodies.append(finger)
        self._finger_servos.append(servo)
        self._finger_sides.append(side)

    def command(self, action: Sequence[float]) -> None:
        """Set up the control body for the next environment step.

        ``action`` holds finite floats; each is clipped to its own range here (speed,
        turn rate, finger opening), so clipping them to [-1, 1] first changes
        nothing. Driving at speed v while turning at rate w is a rotation about the
        instantaneous centre of rotation, v / w to the robot's left. A control body
        turning at w, with the drive joint's anchor at that distance to its right,
        moves the anchor along the unicycle's arc for the whole step, so pymunk
        needs no Python between substeps.

        The joints match velocities, not positions (the drive's max_bias is 0, and
        the heading is re-anchored every step), so only the control body's angle
        and velocities matter; its position is never used and is left where
        pymunk's integration takes it. This runs every step: it sets only what
        changed since the last call.
        """
        speed = min(max(action[0], -MAX_SPEED), MAX_SPEED)
        turn_rate = min(max(TURN_GAIN * action[1], -MAX_TURN_RATE), MAX_TURN_RATE)
        control = self.control_body
        angle = self.body.angle
        control.angle = angle  # re-anchored every step, so a blocked turn cannot wind up
        if turn_rate != self._control_turn_rate:
            control.angular_velocity = turn_rate
            self._control_turn_rate = turn_rate
        if abs(turn_rate) * STEP_SECONDS < STRAIGHT_TURN_EPS:
            control.velocity = (-math.sin(angle) * speed, math.cos(angle) * speed)
            self._control_still = False
            anchor_x = 0.0
        else:
            if not self._control_still:
                control.velocity = (0.0, 0.0)
                self._control_still = True
            anchor_x = speed / turn_rate  # signed; the centre is on the left for > 0
        if anchor_x != self._control_anchor_x:
            self.drive_joint.anchor_a = (anchor_x, 0.0)
            self._control_anchor_x = anchor_x
        if self._finger_servos:
            opening = min(max(FINGER_OPEN_ANGLE - action[2], 0.0), FINGER_OPEN_ANGLE)
            if opening != self._finger_target:
                for servo, side in zip(self._finger_servos, self._finger_sides):
                    servo.phase = -side * opening
                self._finger_target = opening

    def finger_opening(self) -> float:
        """Mean outward angle of the fingers: 0 closed, pi/8 fully open; 0 for sticks."""
        if not self.finger_bodies:
            return 0.0
        left, right = self.finger_bodies
        return 0.5 * ((left.angle - self.body.angle) - (right.angle - self.body.angle))


def _heading_marker(embodiment: Embodiment) -> np.ndarray:
    """A small triangle near the robot's front edge, so images show which way it faces."""
    if embodiment.is_gripper:
        tip, half_base, base_y = 0.17, 0.06, 0.07
    else:
        tip, half_base, base_y = 0.035, 0.04, -0.035
    return np.array([[-half_base, base_y], [half_base, base_y], [0.0, tip]])
