"""The package's five locomotion robots with batched PyBullet calls, the same numbers.

``pybullet_envs_gymnasium``'s robots read their state one joint and one link at a time
(``Joint.get_state``, ``BodyPart.get_pose``: a ``getJointState`` or ``getLinkState`` each, some
parts several times) and set one torque per call (``setJointMotorControl2``): about three calls
per joint and step, each a Python call through ``BulletClient`` and a request to the physics
server, which on Atlas made up most of a step's time outside the physics (docs/benchmarks.md,
the Roboschool section). ``BatchedWalker`` makes one ``getJointStates``, one ``getLinkStates``
per body, one ``getBasePositionAndOrientation`` per body whose base is a part and one
``setJointMotorControlArray`` per step instead, and computes from them what
``WalkerBase.calc_state`` and ``WalkerBase.apply_action`` compute, with the same floating-point
operations in the same order, so that observations, rewards and dynamics are the same to the bit
(``tests/unit/test_pybullet_batched.py`` plays both side by side). Each server request returns
the doubles the per-joint requests return: they read the same fields of the same reply.

The env classes here are the package's with the batched robot; ``batched=False`` (the id
``HopperBulletEnv-v0@batched=False``) builds them with the package's own robot, the reference
the batched one is tested and timed against. ``scn.envs.pybullet.register`` points the
package's ids at these classes.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass

import numpy as np

from scn.envs.pybullet import FirstReset, register
from scn.errors import require

with warnings.catch_warnings():  # its import registers its ids over ours: put ours back, quietly
    warnings.simplefilter("ignore")
    require("pybullet_envs_gymnasium", "roboschool", "the Roboschool tasks (PyBullet)")
    import pybullet
    from pybullet_envs_gymnasium import gym_locomotion_envs as locomotion
    from pybullet_envs_gymnasium import robot_locomotors as robots
register()


@dataclass(frozen=True)
class _Layout:
    """Where a robot's joints and parts are in the simulator, and how to read them in few calls.

    Parts come in the order of ``robot.parts`` (which decides the order of the mean body
    position's sum); ``order`` maps that order to the order they are fetched in.
    """

    joint_body: int
    joint_ids: list[int]
    lower: np.ndarray
    upper: np.ndarray
    link_queries: tuple[tuple[int, list[int]], ...]
    """(body, its link indices) for each body with link parts."""
    base_bodies: tuple[int, ...]
    """The bodies whose base is a part."""
    order: list[int]
    body_row: int
    """The robot body's (``robot_body``) row among the parts."""
    speed_link: tuple[int, int] | None
    """(query, position in it) of the robot body when it is a link: its velocity comes with the
    links' states; None: it is a base, whose velocity is ``getBaseVelocity``'s."""

    @property
    def bodies(self) -> set[int]:
        return {*dict(self.link_queries), *self.base_bodies}


def _body_of(item) -> int:
    return item.bodies[item.bodyIndex]


def _layout(robot) -> _Layout:
    """The layout of a robot whose parts and joints are loaded."""
    joints = robot.ordered_joints
    joint_bodies = {_body_of(j) for j in joints}
    if len(joint_bodies) != 1:
        raise ValueError(f"the batched robot needs its joints on one body, not {joint_bodies}")
    parts = [(_body_of(p), p.bodyPartIndex) for p in robot.parts.values()]
    links: dict[int, list[int]] = {}  # body: its link parts, fetched by one getLinkStates
    for body, link in parts:
        if link >= 0:
            links.setdefault(body, []).append(link)
    bases = tuple(dict.fromkeys(body for body, link in parts if link < 0))
    fetched = [(body, link) for body, ids in links.items() for link in ids]
    fetched += [(body, -1) for body in bases]
    body, link = _body_of(robot.robot_body), robot.robot_body.bodyPartIndex
    speed_link = (list(links).index(body), links[body].index(link)) if link >= 0 else None
    return _Layout(joint_body=joint_bodies.pop(), joint_ids=[j.jointIndex for j in joints],
                   lower=np.array([j.lowerLimit for j in joints]),
                   upper=np.array([j.upperLimit for j in joints]),
                   link_queries=tuple(links.items()), base_bodies=bases,
                   order=[fetched.index(part) for part in parts],
                   body_row=parts.index((body, link)), speed_link=speed_link)


class BatchedWalker:
    """Mixin before a ``WalkerBase`` robot class: its state and torques in batched calls.

    It calls the ``pybullet`` module with the client's id rather than through ``self._p`` (a
    ``BulletClient``, whose attribute lookup costs about as much as some of these calls). The
    layout of parts and joints is rebuilt when ``addToScene`` adds a body (the robot, then
    the floor, which the package's walker envs add to the robot's parts at its first reset); the
    torque scales after each ``robot_specific_reset`` (where the package sets some joints'
    ``power_coef``).
    """

    _layout: _Layout | None = None

    def addToScene(self, bullet_client, bodies):  # noqa: N802  (the package's name)
        found = super().addToScene(bullet_client, bodies)
        # a body already in the layout brings back the same parts (the package's walker envs
        # add the floor again at every reset); a new body has new ones
        if self._layout is not None and not set(np.atleast_1d(bodies)) <= self._layout.bodies:
            self._layout = None
        return found

    def robot_specific_reset(self, bullet_client) -> None:
        super().robot_specific_reset(bullet_client)
        self._torque_scale = np.array([self.power * j.power_coef for j in self.ordered_joints])

    def layout(self) -> _Layout:
        if self._layout is None:
            self._layout = _layout(self)
        return self._layout

    # -- actions --------------------------------------------------------------------------------
    def apply_action(self, a) -> None:
        """``WalkerBase.apply_action``: torque ``power * power_coef * clip(a, -1, 1)`` per joint,
        in double precision as there (each clipped action is made a Python float)."""
        assert np.isfinite(a).all()
        n = len(self.ordered_joints)
        clipped = np.clip(np.asarray(a)[:n], -1, 1).astype(np.float64)
        self._set_torques(self.layout().joint_ids, self._torque_scale * clipped)

    def _set_torques(self, joint_ids: list[int], torques: np.ndarray) -> None:
        pybullet.setJointMotorControlArray(self.layout().joint_body, joint_ids,
                                           pybullet.TORQUE_CONTROL, forces=torques.tolist(),
                                           physicsClientId=self._p._client)

    # -- state ----------------------------------------------------------------------------------
    def calc_state(self) -> np.ndarray:
        """``WalkerBase.calc_state`` from one joint query and one link query per body: the 8 body
        entries, (scaled position, speed) per joint, the foot contacts, clipped to [-5, 5]; sets
        the attributes it sets (``joint_speeds``, ``joints_at_limit``, ``body_xyz``, ...)."""
        layout = self.layout()
        j = self._joint_entries(layout)
        self.joint_speeds = j[1::2]
        self.joints_at_limit = np.count_nonzero(np.abs(j[0::2]) > 0.99)
        more = self._body_entries(*self._read_parts(layout))
        return np.clip(np.concatenate([more, j, self.feet_contact]), -5, +5)

    def _joint_entries(self, layout: _Layout) -> np.ndarray:
        """Per joint, its position scaled to [-1, 1] between its limits and 0.1 times its speed,
        interleaved, as float32 (``Joint.current_relative_position``)."""
        states = pybullet.getJointStates(layout.joint_body, layout.joint_ids,
                                         physicsClientId=self._p._client)
        position = np.array([s[0] for s in states])
        speed = np.array([s[1] for s in states])
        self._scaled = 2 * (position - layout.lower) / (layout.upper - layout.lower) - 1.0
        j = np.empty((len(states), 2), dtype=np.float32)
        j[:, 0] = self._scaled
        j[:, 1] = 0.1 * speed
        return j.ravel()

    def _read_parts(self, layout: _Layout):
        """(xyz of every part in parts order [n, 3], the robot body's (position, orientation), its
        linear velocity)."""
        client = self._p._client
        fetched, speed = [], None
        for k, (body, links) in enumerate(layout.link_queries):
            with_speed = layout.speed_link is not None and layout.speed_link[0] == k
            states = pybullet.getLinkStates(body, links, computeLinkVelocity=int(with_speed),
                                            physicsClientId=client)
            if with_speed:
                speed = states[layout.speed_link[1]][6]
            fetched += states
        fetched += [pybullet.getBasePositionAndOrientation(b, physicsClientId=client)
                    for b in layout.base_bodies]
        if speed is None:
            speed = pybullet.getBaseVelocity(_body_of(self.robot_body), physicsClientId=client)[0]
        n = len(layout.order)
        xyz = itertools.chain.from_iterable(fetched[i][0] for i in layout.order)
        self._parts_xyz = np.fromiter(xyz, dtype=np.float64, count=3 * n).reshape(n, 3)
        return self._parts_xyz, fetched[layout.order[layout.body_row]][:2], speed

    def _body_entries(self, parts_xyz: np.ndarray, body_pose, speed) -> np.ndarray:
        """The 8 body entries of the observation, as ``WalkerBase.calc_state`` computes them: the
        torso's height above its first height, sine and cosine of the angle to the walk target,
        0.3 times the velocity in the yaw frame, roll and pitch."""
        position, orientation = body_pose
        self.body_real_xyz = np.array(position)
        # ndarray.mean's sum and division, without its Python-level argument handling
        n = len(parts_xyz)
        self.body_xyz = (np.add.reduce(parts_xyz[:, 0]) / n, np.add.reduce(parts_xyz[:, 1]) / n,
                         self.body_real_xyz[2])
        self.body_rpy = pybullet.getEulerFromQuaternion(orientation)
        z = self.body_xyz[2]
        if self.initial_z is None:
            self.initial_z = z
        roll, pitch, yaw = self.body_rpy
        dx = self.walk_target_x - self.body_xyz[0]
        dy = self.walk_target_y - self.body_xyz[1]
        self.walk_target_theta = np.arctan2(dy, dx)
        self.walk_target_dist = np.linalg.norm([dy, dx])
        angle_to_target = self.walk_target_theta - yaw
        to_body = np.array([[np.cos(-yaw), -np.sin(-yaw), 0],
                            [np.sin(-yaw), np.cos(-yaw), 0],
                            [0, 0, 1]])
        vx, vy, vz = np.dot(to_body, np.array(speed))
        return np.array([z - self.initial_z, np.sin(angle_to_target), np.cos(angle_to_target),
                         0.3 * vx, 0.3 * vy, 0.3 * vz, roll, pitch], dtype=np.float32)


class BatchedHopper(BatchedWalker, robots.Hopper):
    pass


class BatchedWalker2D(BatchedWalker, robots.Walker2D):
    pass


class BatchedHalfCheetah(BatchedWalker, robots.HalfCheetah):
    pass


class BatchedAnt(BatchedWalker, robots.Ant):
    pass


class BatchedHumanoid(BatchedWalker, robots.Humanoid):
    """The humanoid's own torques: ``Humanoid.apply_action`` scales ``motors`` by
    ``motor_power``, and multiplies the clipped action as a NumPy scalar, so the torque is
    rounded to the action's precision (float32 for float32 actions) before PyBullet gets it."""

    def robot_specific_reset(self, bullet_client) -> None:
        super().robot_specific_reset(bullet_client)
        self._motor_ids = [m.jointIndex for m in self.motors]
        self._motor_gain = [power * self.power for power in self.motor_power]

    def apply_action(self, a) -> None:
        assert np.isfinite(a).all()
        clipped = np.clip(np.asarray(a)[:len(self.motors)], -1, 1)
        gain = np.array(self._motor_gain, dtype=np.result_type(clipped, 1.0))
        self._set_torques(self._motor_ids, (gain * clipped).astype(np.float64))


# -- the envs -----------------------------------------------------------------------------------
class HopperBulletEnv(FirstReset, locomotion.HopperBulletEnv):
    def __init__(self, render_mode=None, batched: bool = True):
        robot = BatchedHopper() if batched else robots.Hopper()
        locomotion.WalkerBaseBulletEnv.__init__(self, robot, render_mode=render_mode)


class Walker2DBulletEnv(FirstReset, locomotion.Walker2DBulletEnv):
    def __init__(self, render_mode=None, batched: bool = True):
        robot = BatchedWalker2D() if batched else robots.Walker2D()
        locomotion.WalkerBaseBulletEnv.__init__(self, robot, render_mode=render_mode)


class HalfCheetahBulletEnv(FirstReset, locomotion.HalfCheetahBulletEnv):
    def __init__(self, render_mode=None, batched: bool = True):
        robot = BatchedHalfCheetah() if batched else robots.HalfCheetah()
        locomotion.WalkerBaseBulletEnv.__init__(self, robot, render_mode=render_mode)


class AntBulletEnv(FirstReset, locomotion.AntBulletEnv):
    def __init__(self, render_mode=None, batched: bool = True):
        robot = BatchedAnt() if batched else robots.Ant()
        locomotion.WalkerBaseBulletEnv.__init__(self, robot, render_mode=render_mode)


class HumanoidBulletEnv(FirstReset, locomotion.HumanoidBulletEnv):
    def __init__(self, render_mode=None, batched: bool = True):
        robot = BatchedHumanoid() if batched else robots.Humanoid()
        locomotion.HumanoidBulletEnv.__init__(self, robot=robot, render_mode=render_mode)



__all__ = ["AntBulletEnv", "BatchedAnt", "BatchedHalfCheetah", "BatchedHopper",
           "BatchedHumanoid", "BatchedWalker", "BatchedWalker2D", "HalfCheetahBulletEnv",
           "HopperBulletEnv", "HumanoidBulletEnv", "Walker2DBulletEnv"]
