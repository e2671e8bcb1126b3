"""``scn/AtlasForwardWalkBulletEnv-v0``: Roboschool's AtlasForwardWalk on PyBullet.

A port of ``RoboschoolAtlasForwardWalk`` (roboschool 1.0.34, ``gym_atlas.py`` and
``gym_forward_walker.py``) onto the robot and scene classes of ``pybullet-envs-gymnasium``:

* robot: ``atlas_v4_with_multisense.urdf`` (from the asset cache, ``scn.envs.pybullet.assets``)
  rooted at the pelvis, self-collision on, its 30 revolute joints all actuated with torque
  ``power * effort_limit * clip(a, -1, 1)``, power 0.30; reset: each joint uniform in
  [-0.1, 0.1] rad at rest, the pelvis placed at z = 1.0 upright with zero velocity;
* scene: the stadium of the package (gravity 9.8), frame skip 8 at timestep 0.0165 / 8;
* observation (70): the forward walker's 8 body terms, 30 (position, speed) joint pairs, 2 foot
  contacts (``WalkerBase.calc_state``), with Roboschool's ``initial_z = 1.5``;
* reward: alive bonus ``4 - knees_at_limit`` while the head is above 1.3 m (else -1, which ends
  the episode), progress towards a target 1 km ahead, electricity cost -2.0, stall-torque cost
  -0.1, joints-at-limit cost -0.2 per joint, feet collision cost -1.0 per foot touching anything
  but the floor (Roboschool's values; the package's own walkers use -0.1 and drop the last);
* 1000 steps per episode (Gymnasium's TimeLimit, as Roboschool's registration).

``AtlasForwardWalkBulletEnv.rewards`` holds the five terms of the last step, in that order.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pybullet
from pybullet_envs_gymnasium.env_bases import MJCFBaseBulletEnv
from pybullet_envs_gymnasium.robot_locomotors import WalkerBase
from pybullet_envs_gymnasium.scene_stadium import SinglePlayerStadiumScene

from scn.envs.pybullet import ATLAS_ID, FirstReset
from scn.envs.pybullet.assets import atlas_urdf
from scn.envs.pybullet.batched import BatchedWalker

TIMESTEP = 0.0165 / 8
FRAME_SKIP = 8


class AtlasRobot(WalkerBase):
    """The Atlas URDF as a forward walker: ``WalkerBase``'s state, potential and torques, loaded
    from a URDF instead of MJCF (the package has no URDF robot base class)."""

    foot_list: ClassVar = ["r_foot", "l_foot"]
    knees: ClassVar = ("l_leg_kny", "r_leg_kny")

    def __init__(self, urdf_path: str, visuals: bool = False):
        WalkerBase.__init__(self, "", "pelvis", action_dim=30, obs_dim=70, power=0.30)
        self.urdf_path = urdf_path
        self.visuals = visuals
        self.loaded = False

    def reset(self, bullet_client) -> np.ndarray:
        """Load the URDF once per physics client, then reset joints and pose; the state [70]."""
        self._p = bullet_client
        if not self.loaded:
            flags = (pybullet.URDF_USE_SELF_COLLISION
                     | pybullet.URDF_USE_SELF_COLLISION_EXCLUDE_ALL_PARENTS)
            if not self.visuals:
                # the meshes are only drawn (collision shapes are primitives): parsing them is
                # ~85% of an env's creation, which ES workers pay for every env they build
                flags |= pybullet.URDF_IGNORE_VISUAL_SHAPES
            body = self._p.loadURDF(self.urdf_path, flags=flags)
            self.objects = [body]
            self.parts, self.jdict, self.ordered_joints, self.robot_body = \
                self.addToScene(self._p, self.objects)
            # Roboschool's URDF robot: each joint's torque scale is its URDF effort limit
            for j in self.ordered_joints:
                j.power_coef = self._p.getJointInfo(body, j.jointIndex)[10]
            self.loaded = True
        self.robot_specific_reset(self._p)
        return self.calc_state()

    def robot_specific_reset(self, bullet_client) -> None:
        WalkerBase.robot_specific_reset(self, bullet_client)
        # Roboschool's set_initial_orientation (random_yaw is False): upright, yaw 0, at rest
        self.robot_body.reset_pose([self.start_pos_x, self.start_pos_y, self.start_pos_z + 1.0],
                                   [0.0, 0.0, 0.0, 1.0])
        self.robot_body.reset_velocity([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        self.initial_z = 1.5
        self.head = self.parts["head"]

    def knees_at_limit(self) -> int:
        """Knees whose scaled position is beyond 0.99 of their range (Roboschool's rule against
        walking on straight legs)."""
        pos = np.array([self.jdict[n].current_relative_position()[0] for n in self.knees],
                       dtype=np.float32)
        return int(np.count_nonzero(np.abs(pos) > 0.99))

    def head_z(self) -> float:
        return self.head.pose().xyz()[2]

    def alive_bonus(self, z: float, pitch: float) -> float:
        """+4 minus the knees at their limit while the head is above 1.3 m, else -1."""
        return 4 - self.knees_at_limit() if self.head_z() > 1.3 else -1


class BatchedAtlasRobot(BatchedWalker, AtlasRobot):
    """``AtlasRobot`` with ``BatchedWalker``'s state and torques; knees and head are read from
    the state ``calc_state`` fetched (``step`` asks for them after it, with no physics between)."""

    def robot_specific_reset(self, bullet_client) -> None:
        super().robot_specific_reset(bullet_client)
        self._knee_rows = [self.ordered_joints.index(self.jdict[n]) for n in self.knees]
        self._head_row = list(self.parts).index("head")

    def knees_at_limit(self) -> int:
        knees = self._scaled[self._knee_rows].astype(np.float32)
        return int(np.count_nonzero(np.abs(knees) > 0.99))

    def head_z(self) -> float:
        return self._parts_xyz[self._head_row, 2]


class AtlasForwardWalkBulletEnv(FirstReset, MJCFBaseBulletEnv):
    """Roboschool's AtlasForwardWalk; see the module docstring."""

    electricity_cost = -2.0
    stall_torque_cost = -0.1
    foot_collision_cost = -1.0
    joints_at_limit_cost = -0.2
    floor_in_parts = False  # the floor is looked up apart (``reset``), not a part of the robot

    def __init__(self, render_mode: str | None = None, batched: bool = True):
        # checked here so that a missing or corrupt cache is a one-line error at creation
        robot = (BatchedAtlasRobot if batched else AtlasRobot)(
            str(atlas_urdf()), visuals=render_mode is not None)
        MJCFBaseBulletEnv.__init__(self, robot, render_mode=render_mode)
        self.stateId = -1
        self.rewards = [0.0] * 5

    @property
    def dt(self) -> float:
        """Seconds per env step."""
        return TIMESTEP * FRAME_SKIP

    def create_single_player_scene(self, bullet_client):
        self.stadium_scene = SinglePlayerStadiumScene(bullet_client, gravity=9.8,
                                                      timestep=TIMESTEP, frame_skip=FRAME_SKIP)
        return self.stadium_scene

    def reset(self, seed=None, options=None):
        # as the package's walkers: every episode starts from the simulator state saved after the
        # first reset, so an episode depends on its seed alone, not on the episodes before it
        if self.stateId >= 0:
            self._p.restoreState(self.stateId)
        obs, info = super().reset(seed=seed, options=options)  # FirstReset, then the package's
        if self.stateId < 0:
            # the floor's (body, link) ids; the package adds the floor to the robot's parts,
            # which would shift the mean body position, so it is looked up separately here
            self.floor = {(b, -1) for b in self.stadium_scene.ground_plane_mjcf
                          if self._p.getBodyInfo(b)[0].decode() == "floor"}
            self.stateId = self._p.saveState()
        return obs, info

    def _feet_contacts(self) -> float:
        """Sets the robot's foot-floor flags; the feet collision cost of this step."""
        cost = 0.0
        robot = self.robot
        for i, foot in enumerate(robot.feet):
            touching = {(c[2], c[4]) for c in foot.contact_list()}
            robot.feet_contact[i] = 1.0 if touching & self.floor else 0.0
            if touching - self.floor:
                cost += self.foot_collision_cost
        return cost

    def step(self, a):
        a = np.asarray(a, dtype=np.float64)
        robot = self.robot
        robot.apply_action(a)
        self.scene.global_step()
        state = robot.calc_state()  # also sets robot.joint_speeds and robot.joints_at_limit
        alive = float(robot.alive_bonus(state[0] + robot.initial_z, robot.body_rpy[1]))
        done = alive < 0 or not np.isfinite(state).all()
        potential_old = self.potential
        self.potential = robot.calc_potential()
        progress = float(self.potential - potential_old)
        feet_collision_cost = self._feet_contacts()
        electricity_cost = self.electricity_cost * float(np.abs(a * robot.joint_speeds).mean())
        electricity_cost += self.stall_torque_cost * float(np.square(a).mean())
        joints_at_limit_cost = float(self.joints_at_limit_cost * robot.joints_at_limit)
        self.rewards = [alive, progress, electricity_cost, joints_at_limit_cost,
                        feet_collision_cost]
        self.frame += 1
        # Roboschool computes the contacts after the state: the returned state carries the
        # previous step's foot flags, as there
        return state.astype(np.float32), float(sum(self.rewards)), bool(done), False, {}

    def close(self):
        MJCFBaseBulletEnv.close(self)
        self.stateId = -1
        self.robot.loaded = False


__all__ = ["ATLAS_ID", "AtlasForwardWalkBulletEnv", "AtlasRobot", "BatchedAtlasRobot"]
