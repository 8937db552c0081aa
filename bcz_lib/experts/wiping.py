"""Wiping a surface with a held tool (chapter 2; paper §4, App. B).

:class:`WipeExpert` -- "wipe Y with X": grasp the tool, carry it over the
target, lower it until it touches (the inner floor of a bowl or tray, or the
table; a tool too long for a bowl, the brush, goes in head first with its
handle over the rim and tilts onto rim and floor), open the fingers to the
tool's width so it rests on the surface, and shove it back and forth along the
finger axis within the target's free space.
"""

from __future__ import annotations

import math

import numpy as np

from bcz_lib.experts.base import closure_for_opening
from bcz_lib.experts.contact_base import (CLOSED, OPEN, ContactExpert, clear_direction, finger_yaw, footprint_z,
                                          grasp_pose, unit, yaw_action)
from bcz_lib.object_sets import TABLE_SURFACE
from bcz_lib.world_state import WorldState


class WipeExpert(ContactExpert):
    """wipe ("wipe Y with X", chapter 2; paper §4, App. B): rub the held tool over the target.

    Phases: ``grasp`` (low on the tool, lift 5 cm) -> ``carry`` (above the
    wiping spot, turning the hand so the fingers line up with the stroke
    axis) -> ``press`` (down until the tool touches the target) -> ``stroke``
    (back and forth inside the target's free space; the path counts relative
    to the target). A slip sends it back to ``grasp``. In bowls too small for
    the tool (the brush) the held head goes inside with the handle over the
    rim; loosely held, the brush tilts onto the rim and the floor, and the head
    is stroked tangentially (:data:`TILT_IN_BOWL`; the handle slides along
    the rim). Stroking on the rim instead pivoted the brush off it.

    What makes it reliable in simulation (a position-servoed arm cannot press
    lightly, and MuJoCo's soft friction lets a pressed tool creep in the grasp):

    * Once the tool touches, the fingers *open to the tool's width + 1 mm*
      (:data:`SQUEEZE`): the tool rests on the surface under its own weight,
      always in contact, and the fingers only shove it back and forth.
      Strokes therefore run *along the finger axis* (the pads push it).
    * The hand height is closed loop on contact, not a depth: the tool's
      bottom is commanded :data:`PRESS` into the surface at first touch, 1 mm
      lower whenever contact is lost, never below :data:`FINGER_CLEARANCE`
      (fingertips on the surface would jam the stroke). A stroke also turns
      when the tool stops moving (blocked).
    * Inside a bowl the stroke length keeps the tool's corners off the wall
      (decided once per grasp); tilted, the fingers' outer faces off it.
    * A tool that dropped out of the loose fingers (it landed tilted in a
      container) makes the hand come down 2 mm a step to enclose it again.
    """

    PRESS = 0.002  # metres the tool's bottom is commanded into the surface at first touch
    FINGER_CLEARANCE = 0.021  # lowest grip height above the surface: fingertips ~5 mm clear of it
    SQUEEZE = -0.001  # finger opening while stroking: the tool's width + 1 mm (it rests on the surface)
    STROKE_SPEED = 0.25  # fraction of the 5 cm/step limit while stroking
    RIM_SPEED = 0.5  # on a bowl's rim (held firmly: a loosely held brush would pivot off the rim)
    GRASP_ABOVE_BOTTOM = 0.026  # grip height above the tool's bottom (fingertips 1 cm above it)
    TILT_IN_BOWL = True  # a tool too long for a bowl: head inside, tilted over the rim (False: on the rim)
    TILT_SPEED = 0.3  # stroking the tilted tool's head inside a bowl (short strokes: a little faster)
    FINGER_WIDTH = 0.012  # how far a finger's outer face is beyond its pad

    def setup(self, env) -> None:  # noqa: ANN001
        state = env.world_state()
        self.tool = self.task.objects[0]
        self.target = None if self.task.target in (None, TABLE_SURFACE) else self.task.target
        self.contact_name = "table" if self.target is None else self.target
        self.grasp_phase = "above"
        self.sign = 1.0
        self.press_z = None
        self.in_bowl = None
        tool = state.objects[self.tool]
        # low tools (the towel, 2 cm): the fingers hold its top 1.3 cm
        self.above_bottom = min(self.GRASP_ABOVE_BOTTOM, 2 * footprint_z(tool) + 0.003)
        if self.target is None:
            self.axis = clear_direction(state, self.tool, 0.08, behind=0.08, rng=self.rng)
        self.start_xy = tool.pos[:2].copy()  # where a table wipe's strokes centre when resumed
        self.goto("grasp")

    can_resume = True

    def infer_phase(self, env, state: WorldState) -> str:  # noqa: ANN001
        """``stroke`` with the tool on the surface between the (loose) fingers, ``press`` held right
        above the wiping spot, ``carry`` held elsewhere, else ``grasp`` in the sub-phase the scene
        shows. Resumed, the strokes run about the spot where the tool started (on the table), their
        direction is where the controller is heading, and the pressing height is the commanded one."""
        tool = state.objects[self.tool]
        pos = self.grip_pos(env)
        self.press_z, self.in_bowl, self.last_xy, self.stall = None, None, None, 0
        self.table_spot = self.start_xy
        between = float(np.linalg.norm(grasp_pose(tool)[0][:2] - pos[:2])) < 0.04 and tool.tilt <= 0.5
        if between and state.touching(self.tool, self.contact_name) and state.touching(self.tool, "gripper"):
            centre, axis, _, surface = self.spot(env, state)
            heading = float((self.commanded(env)[:2] - pos[:2]) @ axis)
            self.sign = 1.0 if heading >= 0 else -1.0
            self.press_z = max(float(self.commanded(env)[2]), surface + self.FINGER_CLEARANCE)
            self.loose = float(np.clip(self.closure(env), 0.0, 1.0))
            return "stroke"
        if self.holding(env, state, self.tool):
            centre, _, _, _ = self.spot(env, state)
            return "press" if float(np.linalg.norm(pos[:2] - centre)) < 0.015 else "carry"
        self.grasp_phase = self.infer_grasp_phase(env, state, self.tool, lift=0.05, above_bottom=self.above_bottom)
        return "grasp"

    def spot(self, env, state: WorldState) -> tuple[np.ndarray, np.ndarray, float, float]:  # noqa: ANN001
        """(centre xy of the strokes, stroke axis, stroke half-length, height of the surface)."""
        if self.target is None:
            return self.table_spot, self.axis, 0.05, 0.0
        tgt = state.objects[self.target]
        c = tgt.container
        assert c is not None
        floor = float(tgt.pos[2] + c.floor_z)
        grip = self.grip_pos(env)
        if c.inner_half_xy is not None:  # tray: along its long axis
            axis = unit(tgt.rotation[:2, 0])
            reach = c.inner_half_xy[0] - self.tool_extent(state, axis, grip) - 0.015
            return tgt.pos[:2], axis, float(np.clip(reach, 0.01, 0.06)), floor
        # bowls: along the finger axis as it is (the tool's narrow side), inside if it fits
        yaw = finger_yaw(env)
        axis = np.array([math.cos(yaw), math.sin(yaw)])
        across = np.array([-axis[1], axis[0]])
        if self.in_bowl is None:  # decided once per grasp: do the tool's corners stay inside the wall?
            room = (c.inner_radius - 0.003) ** 2 - self.tool_extent(state, across, grip) ** 2
            self.half = math.sqrt(max(room, 0.0)) - self.tool_extent(state, axis, grip)
            self.in_bowl = self.half > 0.005
        if self.in_bowl:
            return tgt.pos[:2], axis, float(min(self.half, 0.03)), floor
        if self.TILT_IN_BOWL:
            # too long for the bowl (the brush): the head (held) goes inside, the handle sticks out over
            # the rim; the loosely held tool tilts onto the rim and the floor, and the head is rubbed
            # across the floor along the finger axis (tangential to the rim: the handle slides along it)
            reach = self.opening(env) / 2 + self.FINGER_WIDTH  # the fingers' outer faces along the axis
            half = float(np.clip(c.inner_radius - reach - 0.006, 0.008, 0.03))
            return tgt.pos[:2], axis, half, floor
        # the rim, where it runs parallel to the fingers: of the two such points the nearer one
        radial = across if across @ (grip[:2] - tgt.pos[:2]) >= 0 else -across
        return tgt.pos[:2] + radial * (c.inner_radius + 0.004), axis, 0.035, floor + c.wall_height

    def tool_extent(self, state: WorldState, axis: np.ndarray, grip: np.ndarray) -> float:
        """How far the tool reaches beyond the grip point along ±``axis`` (the larger side)."""
        return float(np.max(np.abs(self._tool_corners(state, grip) @ axis)))

    def tool_radius(self, state: WorldState, grip: np.ndarray) -> float:
        """How far the tool reaches from the grip point in any horizontal direction."""
        return float(np.max(np.linalg.norm(self._tool_corners(state, grip), axis=1)))

    def _tool_corners(self, state: WorldState, grip: np.ndarray) -> np.ndarray:
        tool = state.objects[self.tool]
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * tool.half_size
        return tool.pos[:2] + (corners @ tool.rotation.T)[:, :2] - grip[:2]

    def plan(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        pos = self.grip_pos(env)
        if self.phase == "grasp":
            act = self.grasp_step(env, state, self.tool, lift=0.05, above_bottom=self.above_bottom)
            if act is not None:
                return act
            self.table_spot = pos[:2].copy()
            self.in_bowl = None
            self.goto("carry")
        tool = state.objects[self.tool]
        # while stroking the hand only loosely encloses the tool: lost = no longer between the fingers
        lost = (float(np.linalg.norm(grasp_pose(tool)[0][:2] - pos[:2])) > 0.04 or tool.tilt > 0.5
                if self.phase == "stroke" else not self.holding(env, state, self.tool))
        if lost:
            self.grasp_phase = "above"
            self.press_z = None
            self.goto("grasp")
            return self.still(OPEN)
        centre, axis, half, surface = self.spot(env, state)
        align = yaw_action(env, math.atan2(axis[1], axis[0]))  # fingers along the stroke axis
        tool_below = float(pos[2] - (tool.pos[2] - footprint_z(tool)))  # grip height above the tool's bottom
        if self.phase == "carry":
            top = surface + 0.06
            if self.target is not None:
                tgt = state.objects[self.target]
                top = max(top, float(tgt.pos[2] + footprint_z(tgt)) + 0.03)
            goal = np.r_[centre, top + tool_below]
            if pos[2] < goal[2] - 0.02 and np.linalg.norm(pos[:2] - centre) > 0.03:
                goal = np.r_[pos[:2], goal[2]]  # rise first
            aligned = abs(axis @ self.finger_axis(env)[:2]) > 0.99
            if np.linalg.norm(pos[:2] - centre) < 0.015 and abs(pos[2] - goal[2]) < 0.02 and aligned:
                self.goto("press")
            return self.move(env, goal, CLOSED, rotation=align)
        lowest = surface + self.FINGER_CLEARANCE
        touching = state.touching(self.tool, self.contact_name)
        if self.phase == "press":  # down until the tool's bottom touches: then hold that height
            goal_z = max(surface + tool_below - self.PRESS, lowest)
            if touching or abs(pos[2] - goal_z) < 0.004:
                self.press_z = max(float(self.commanded(env)[2]) - self.PRESS, lowest)
                tilted = self.in_bowl is False and self.TILT_IN_BOWL
                if tilted:  # the handle touched the rim: on down until the head reaches the floor
                    self.press_z = max(goal_z, lowest)
                self.last_xy, self.stall = None, 0
                # from now on the tool rests on the surface, loosely enclosed by the fingers
                self.loose = (CLOSED if self.in_bowl is False and not tilted
                              else closure_for_opening(self.opening(env) - self.SQUEEZE))
                self.goto("stroke")
            return self.move(env, np.r_[centre, goal_z], CLOSED, speed=self.slow(0.3), rotation=align)
        # stroke: back and forth along the axis through the centre, pressing lightly
        if not touching:
            self.press_z = max(self.press_z - 0.001, lowest)
        if self.target is not None and not state.touching(self.tool, "gripper"):  # it dropped out of the loose fingers (landed tilted): lower
            self.press_z = max(self.press_z - 0.002, lowest)
        rel = tool.pos[:2] - (np.zeros(2) if self.target is None else state.objects[self.target].pos[:2])
        moved = np.inf if self.last_xy is None else float(np.linalg.norm(rel - self.last_xy))
        self.last_xy = rel
        self.stall = self.stall + 1 if moved < 0.001 else 0
        along = float((pos[:2] - centre) @ axis)
        if along * self.sign > half - min(0.004, half / 2) or self.stall >= 3:  # the end of a stroke, or blocked: turn
            self.sign, self.stall = -self.sign, 0
        target = centre + axis * (self.sign * (half + 0.01))
        lateral = (pos[:2] - centre) - axis * along
        target = target - 0.5 * lateral
        return self.move(env, np.r_[target, self.press_z], self.loose, speed=self.slow(self.STROKE_SPEED if self.in_bowl is not False else
                                                    self.TILT_SPEED if self.TILT_IN_BOWL else self.RIM_SPEED), flat=True,
                         rotation=align)


__all__ = ["WipeExpert"]
