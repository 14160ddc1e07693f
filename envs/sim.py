"""PyBullet simulation of Solo-12 on flat ground (or an :mod:`envs.terrain` terrain), one
physics client per instance.

Every PyBullet call passes ``physicsClientId`` so several :class:`Solo12Sim` coexist in one
process (vectorised envs, tests). The hot paths :meth:`Solo12Sim.step` and
:meth:`Solo12Sim.state` make a fixed, small number of PyBullet calls and no per-joint Python
loops: one ``setJointMotorControlArray`` + ``stepSimulation``; one ``getJointStates``.

Conventions (``docs/robot.md``): world z up, ground at z = 0, quaternions x, y, z, w, feet
FL, FR, HL, HR, joint torques in the order of :data:`~envs.robot_model.ACTUATED_JOINTS`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import pybullet as p
import pybullet_data

from envs._native import STATE_LAYOUT, STATE_SIZE, state_vector
from envs.robot_model import (
    ACTUATED_JOINTS,
    FOOT_LINKS,
    STANDING_Q,
    standing_base_height,
    urdf_path,
)
from envs.terrain import Terrain
from envs.validation import check_scalar

__all__ = ["STATE_SIZE", "STATE_SLICES", "Contacts", "SimState", "Solo12Sim"]

#: Largest push (N·s) accepted by :meth:`Solo12Sim.apply_push` (≈ 8 m/s on 2.5 kg).
MAX_PUSH_IMPULSE = 20.0

_N_LINKS = 16
# Map PyBullet link index (+1, so the base -1 maps to 0) to the foot slot, -1 for non-feet.
_FOOT_SLOT = np.full(_N_LINKS + 1, -1, dtype=int)
_FOOT_SLOT[np.asarray(FOOT_LINKS) + 1] = np.arange(4)


#: Where each named part of a :class:`SimState` lies in ``SimState.vector``: the layout
#: the compiled kernels read and write (``envs._native.STATE_LAYOUT``), defined there once.
STATE_SLICES = {name: slice(start, start + size) for name, start, size in STATE_LAYOUT}
_POS, _QUAT, _LIN, _ANG, _Q, _DQ = (STATE_SLICES[name] for name in
                                    ("base_pos", "base_quat", "base_lin_vel", "base_ang_vel", "q", "dq"))


@dataclass(frozen=True, slots=True)
class SimState:
    """Robot state read from the simulator (world frame unless stated): one (37,) array and
    the time. The named parts are views of ``vector`` (:data:`STATE_SLICES`), taken when
    read: building the state every physics step then costs two fields, not eight."""

    #: (37,) base position, quaternion, linear and angular velocity, joint positions and
    #: velocities (:data:`STATE_SLICES`; one copy logs a whole state)
    vector: np.ndarray
    t: float  #: simulated time since the last reset (s)

    @property
    def base_pos(self) -> np.ndarray:
        """(3,) base link position (m)."""
        return self.vector[_POS]

    @property
    def base_quat(self) -> np.ndarray:
        """(4,) base orientation, x y z w."""
        return self.vector[_QUAT]

    @property
    def base_lin_vel(self) -> np.ndarray:
        """(3,) base linear velocity, world frame (m/s)."""
        return self.vector[_LIN]

    @property
    def base_ang_vel(self) -> np.ndarray:
        """(3,) base angular velocity, world frame (rad/s)."""
        return self.vector[_ANG]

    @property
    def q(self) -> np.ndarray:
        """(12,) joint positions (rad)."""
        return self.vector[_Q]

    @property
    def dq(self) -> np.ndarray:
        """(12,) joint velocities (rad/s)."""
        return self.vector[_DQ]


@dataclass(frozen=True, slots=True)
class Contacts:
    """Ground contacts after the last step."""

    foot_contact: np.ndarray  #: (4,) bool, foot touching the ground (normal force > 0)
    foot_force: np.ndarray  #: (4,) total normal force per foot (N)
    body_contact: bool  #: any non-foot link of the robot touching the ground


def _vector(name: str, value, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != size or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {size} finite numbers, got {value!r}")
    return arr


class Solo12Sim:
    """Solo-12 on a flat plane in its own PyBullet client, driven by joint torques.

    :param gui: open the PyBullet GUI (only one GUI client per process) instead of DIRECT.
    :param collision: ``"lean"`` (sphere feet, boxes: physics ≈ 2.3× faster than the mesh
        model under torque control, ≈ 35 vs 80 µs a step here) or ``"mesh"`` (stock
        convex hulls).
    :param dt: physics time step (s), in (0, 0.01].
    :param friction: ground lateral friction, finite in (0, 5]; the feet carry 1.0 and
        PyBullet multiplies, so this is the effective foot-ground friction.
    :param torque_limit: symmetric joint torque clip (N·m), finite in (0, 100].
    :param added_mass: extra mass (kg) at the base origin, in [0, 5].
    :param ground: ``"plane"`` (default: an infinite collision plane, the cheapest ground)
        or ``"stock"`` (pybullet_data's ``plane.urdf``, a 200 m × 200 m × 10 m box, what
        PyBullet's own examples load; its box-vs-hull contacts cost more: the stock mesh
        model steps ≈ 5× real time on it against ≈ 8× on ``"plane"`` here).
    :param terrain: an :class:`~envs.terrain.Terrain` to walk on; ``None`` or a flat one
        keep the ground above unchanged (the very same world). Any other terrain's body
        (tops at z = 0, pit floor included) replaces the ground: :attr:`plane` is then the
        terrain body, so friction, contacts and fall checks apply to it; ``ground`` must
        stay ``"plane"``. The robot's default reset pose stands on its start platform.
    :param visuals: give a terrain its visual meshes (for the GUI and camera images).
        PyBullet keeps a world's meshes after the world is closed (about 10 MB a terrain's
        visuals, 3 MB its collision mesh), so a process that builds a terrain per episode
        without rendering leaves them out.
    """

    def __init__(
        self,
        gui: bool = False,
        collision: str = "lean",
        dt: float = 0.001,
        friction: float = 0.8,
        torque_limit: float = 2.7,
        added_mass: float = 0.0,
        ground: str = "plane",
        terrain: "Terrain | None" = None,
        visuals: bool = True,
    ) -> None:
        self._client = -1  # set first so close()/__del__ work if validation fails
        if ground not in ("plane", "stock"):
            raise ValueError(f"ground must be one of {{'plane', 'stock'}}, got {ground!r}")
        self.ground = ground
        if terrain is not None:
            if not isinstance(terrain, Terrain):
                raise ValueError(f"terrain must be an envs.terrain.Terrain or None, got {terrain!r}")
            if not terrain.is_flat and ground != "plane":
                raise ValueError(f"ground must be 'plane' with a non-flat terrain (it replaces the ground), "
                                 f"got {ground!r}")
        self._terrain = terrain
        if collision not in ("lean", "mesh"):
            raise ValueError(f"collision must be one of {{'lean', 'mesh'}}, got {collision!r}")
        self._dt = check_scalar("dt", dt, 0.0, 0.01, lo_open=True)
        friction = check_scalar("friction", friction, 0.0, 5.0, lo_open=True)
        self._torque_limit = check_scalar(
            "torque_limit", torque_limit, 0.0, 100.0, lo_open=True
        )
        self._added_mass = check_scalar("added_mass", added_mass, 0.0, 5.0, lo_open=False)
        self.collision = collision
        self._standing_height = standing_base_height(collision)

        self._client = p.connect(p.GUI if gui else p.DIRECT)
        if self._client < 0:
            raise RuntimeError("could not connect to PyBullet (a GUI client already open?)")
        cid = self._client
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=self._dt, physicsClientId=cid)
        if terrain is None or terrain.is_flat:
            self._plane = self._create_plane()
        else:
            self._plane = terrain.build(cid, visuals=visuals)
        self._robot = p.loadURDF(
            urdf_path(collision),
            basePosition=(0.0, 0.0, self._standing_height),
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=cid,
        )
        if self._added_mass > 0.0:
            # A point mass at the base origin: mass changes, the base inertia does not.
            base_mass = p.getDynamicsInfo(self._robot, -1, physicsClientId=cid)[0]
            p.changeDynamics(
                self._robot, -1, mass=base_mass + self._added_mass, physicsClientId=cid
            )
        self._total_mass = float(
            sum(p.getDynamicsInfo(self._robot, i, physicsClientId=cid)[0] for i in range(-1, _N_LINKS))
        )
        # PyBullet's default velocity motors would fight TORQUE_CONTROL: switch them off.
        p.setJointMotorControlArray(
            self._robot,
            ACTUATED_JOINTS,
            p.VELOCITY_CONTROL,
            targetVelocities=[0.0] * 12,
            forces=[0.0] * 12,
            physicsClientId=cid,
        )
        self.set_friction(friction)
        self._pending_force: np.ndarray | None = None
        self._t = 0.0
        self.reset()

    # ------------------------------------------------------------------ setup helpers
    def _create_plane(self) -> int:
        """Infinite collision plane at z = 0 (cheaper than plane.urdf's 200 m box) plus,
        when pybullet_data ships it, the checkered visual mesh for rendering; with
        ``ground="stock"`` pybullet_data's ``plane.urdf`` itself."""
        cid = self._client
        if self.ground == "stock":
            return p.loadURDF(os.path.join(pybullet_data.getDataPath(), "plane.urdf"),
                              physicsClientId=cid)
        shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        visual = -1
        mesh = os.path.join(pybullet_data.getDataPath(), "plane100.obj")
        if os.path.isfile(mesh):  # rendering without a textured floor is still fine
            visual = p.createVisualShape(p.GEOM_MESH, fileName=mesh, physicsClientId=cid)
        return p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=shape,
            baseVisualShapeIndex=visual,
            physicsClientId=cid,
        )

    # ------------------------------------------------------------------ properties
    @property
    def client(self) -> int:
        """PyBullet physics client id (-1 once closed)."""
        return self._client

    @property
    def robot(self) -> int:
        """PyBullet body id of the robot."""
        return self._robot

    @property
    def plane(self) -> int:
        """PyBullet body id of the ground (the terrain body on a non-flat terrain)."""
        return self._plane

    @property
    def terrain(self) -> "Terrain | None":
        """The terrain given at construction (``None``: flat ground)."""
        return self._terrain

    @property
    def dt(self) -> float:
        """Physics time step (s)."""
        return self._dt

    @property
    def torque_limit(self) -> float:
        """Joint torque clip (N·m)."""
        return self._torque_limit

    @property
    def friction(self) -> float:
        """Current ground lateral friction."""
        return self._friction

    @property
    def total_mass(self) -> float:
        """Robot mass (kg) as simulated, added mass included."""
        return self._total_mass

    @property
    def standing_height(self) -> float:
        """Default reset base height (m): feet just touching the ground in ``STANDING_Q``."""
        return self._standing_height

    @property
    def t(self) -> float:
        """Simulated time since the last reset (s)."""
        return self._t

    # ------------------------------------------------------------------ control
    def reset(
        self,
        base_pos=None,
        base_quat=(0.0, 0.0, 0.0, 1.0),
        q=STANDING_Q,
        dq=None,
        base_lin_vel=None,
        base_ang_vel=None,
    ) -> SimState:
        """Teleport the robot and zero the clock.

        :param base_pos: (3,) base position; default ``(0, 0, standing_height)`` which puts
            the feet on the ground in the standing pose.
        :param base_quat: (4,) base orientation x y z w (normalised here).
        :param q: (12,) joint positions.
        :param dq: (12,) joint velocities, default zeros.
        :param base_lin_vel: (3,) world base linear velocity, default zeros.
        :param base_ang_vel: (3,) world base angular velocity, default zeros.
        :returns: the new state.
        """
        cid = self._check_open()
        pos = (
            np.array([0.0, 0.0, self._standing_height])
            if base_pos is None
            else _vector("base_pos", base_pos, 3)
        )
        quat = _vector("base_quat", base_quat, 4)
        norm = float(np.linalg.norm(quat))
        if norm < 1e-9:
            raise ValueError(f"base_quat must be a non-zero quaternion, got {base_quat!r}")
        quat = quat / norm
        qj = _vector("q", q, 12)
        dqj = np.zeros(12) if dq is None else _vector("dq", dq, 12)
        lin = np.zeros(3) if base_lin_vel is None else _vector("base_lin_vel", base_lin_vel, 3)
        ang = np.zeros(3) if base_ang_vel is None else _vector("base_ang_vel", base_ang_vel, 3)
        # PyBullet keeps the contact manifolds of the old pose across a teleport: landing
        # where contacts already were adds new points next to the stale ones (measured: 4,
        # 8, 12, 16 points after successive resets of the standing robot), which tripled the
        # lean step cost and perturbs the contact solve. Moving the robot out of contact
        # range and running collision detection once drops them.
        p.resetBasePositionAndOrientation(self._robot, (0.0, 0.0, 1e3), (0.0, 0.0, 0.0, 1.0), physicsClientId=cid)
        p.performCollisionDetection(physicsClientId=cid)
        p.resetBasePositionAndOrientation(self._robot, pos.tolist(), quat.tolist(), physicsClientId=cid)
        p.resetBaseVelocity(self._robot, lin.tolist(), ang.tolist(), physicsClientId=cid)
        p.resetJointStatesMultiDof(
            self._robot,
            ACTUATED_JOINTS,
            targetValues=[[v] for v in qj.tolist()],
            targetVelocities=[[v] for v in dqj.tolist()],
            physicsClientId=cid,
        )
        self._pending_force = None
        self._t = 0.0
        return self.state()

    def step(self, tau: np.ndarray) -> None:
        """Apply joint torques for one physics step.

        :param tau: (12,) joint torques (N·m), clipped to ±``torque_limit``.
        """
        cid = self._client
        if cid < 0:
            raise RuntimeError("Solo12Sim is closed")
        lim = self._torque_limit
        tau = np.asarray(tau, dtype=float)
        # The common case, already within the limit (the controller clips), is checked on
        # Python floats: a fraction of numpy's per-call cost on 12 values. min/max can skip a
        # NaN, the sum cannot (and a NaN would silently poison the solver).
        forces = tau.tolist() if tau.shape == (12,) else None
        if forces is None or not (-lim <= min(forces) and max(forces) <= lim and math.isfinite(sum(forces))):
            forces = self._clipped_torques(tau)
        if self._pending_force is not None:
            # External forces are cleared by PyBullet after each stepSimulation, so a push
            # is a force impulse/dt during exactly this step.
            base_pos = p.getBasePositionAndOrientation(self._robot, physicsClientId=cid)[0]
            p.applyExternalForce(
                self._robot,
                -1,
                self._pending_force.tolist(),
                base_pos,
                p.WORLD_FRAME,
                physicsClientId=cid,
            )
            self._pending_force = None
        p.setJointMotorControlArray(
            self._robot, ACTUATED_JOINTS, p.TORQUE_CONTROL, forces=forces, physicsClientId=cid
        )
        p.stepSimulation(cid)          # positionally, as in state()
        self._t += self._dt

    def _clipped_torques(self, tau) -> list:
        """``tau`` clipped to ±``torque_limit`` as a list; a wrong shape or a NaN raises."""
        lim = self._torque_limit
        tau = np.clip(tau, -lim, lim)
        if tau.shape != (12,):
            raise ValueError(f"tau must have shape (12,), got {tau.shape}")
        if not np.all(np.isfinite(tau)):
            raise ValueError("tau must be finite")
        return tau.tolist()

    def apply_push(self, impulse) -> None:
        """Push the base with a world-frame impulse spread over the next :meth:`step`.

        :param impulse: (2,) horizontal or (3,) impulse (N·s), finite, norm ≤ 20 N·s.
            Several pushes before one step add up.
        :raises ValueError: on a wrong size, a non-finite value or too large a norm.
        """
        self._check_open()
        arr = np.asarray(impulse, dtype=float).reshape(-1)
        if arr.size not in (2, 3):
            raise ValueError(f"impulse must have 2 or 3 entries, got {arr.size}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"impulse must be finite, got {arr.tolist()}")
        if arr.size == 2:
            arr = np.append(arr, 0.0)
        total = arr if self._pending_force is None else arr + self._pending_force * self._dt
        if float(np.linalg.norm(total)) > MAX_PUSH_IMPULSE:
            raise ValueError(
                f"impulse norm must be <= {MAX_PUSH_IMPULSE:g} N·s, got {np.linalg.norm(total):.3g}"
            )
        self._pending_force = total / self._dt

    def set_friction(self, mu: float) -> None:
        """Set the ground lateral friction (effective foot friction, the feet carry 1.0).

        :param mu: friction coefficient, finite in (0, 5].
        """
        cid = self._check_open()
        mu = check_scalar("friction", mu, 0.0, 5.0, lo_open=True)
        p.changeDynamics(self._plane, -1, lateralFriction=mu, physicsClientId=cid)
        self._friction = mu

    # ------------------------------------------------------------------ reading
    def state(self) -> SimState:
        """Current robot state (base link pose and velocities, joints, time)."""
        cid = self._client
        if cid < 0:
            raise RuntimeError("Solo12Sim is closed")
        robot = self._robot
        # the client id positionally: PyBullet's keyword parsing costs ~0.4 µs a call here
        pos, quat = p.getBasePositionAndOrientation(robot, cid)
        lin, ang = p.getBaseVelocity(robot, cid)
        # PyBullet's tuples straight into one array (compiled, envs/_native.c), handed out as
        # views: the state is read every physics step.
        flat = state_vector(pos, quat, lin, ang, p.getJointStates(robot, ACTUATED_JOINTS, cid))
        return SimState(flat, self._t)

    def _foot_link_states(self) -> list:
        cid = self._check_open()
        return p.getLinkStates(
            self._robot,
            FOOT_LINKS,
            computeLinkVelocity=1,
            computeForwardKinematics=1,  # valid right after reset() too
            physicsClientId=cid,
        )

    def foot_positions(self) -> np.ndarray:
        """(4, 3) world positions of the foot frames (sphere centres), FL FR HL HR."""
        states = self._foot_link_states()
        return np.array([s[4] for s in states])

    def foot_velocities(self) -> np.ndarray:
        """(4, 3) world linear velocities of the foot frames, FL FR HL HR.

        PyBullet reports the velocity of the link's centre of mass; shift it to the link
        frame with v_frame = v_com + ω × (p_frame − p_com) (0.36 mm lever on Solo-12).
        """
        states = self._foot_link_states()
        com = np.array([s[0] for s in states])
        frame = np.array([s[4] for s in states])
        lin = np.array([s[6] for s in states])
        ang = np.array([s[7] for s in states])
        return lin + np.cross(ang, frame - com)

    def contacts(self) -> Contacts:
        """Robot-ground contacts computed by the last :meth:`step` (none right after reset)."""
        cid = self._check_open()
        points = p.getContactPoints(bodyA=self._robot, bodyB=self._plane, physicsClientId=cid)
        force = np.zeros(4)
        body = False
        if points:
            links = np.fromiter((c[3] for c in points), dtype=int, count=len(points))
            normal = np.fromiter((c[9] for c in points), dtype=float, count=len(points))
            slot = _FOOT_SLOT[links + 1]
            is_foot = slot >= 0
            np.add.at(force, slot[is_foot], normal[is_foot])
            body = bool(np.any(normal[~is_foot] > 0.0))
        return Contacts(foot_contact=force > 0.0, foot_force=force, body_contact=body)

    def body_contact(self) -> bool:
        """``contacts().body_contact`` without the per-foot forces (the fall check's need)."""
        cid = self._check_open()
        points = p.getContactPoints(bodyA=self._robot, bodyB=self._plane, physicsClientId=cid)
        return any(c[9] > 0.0 and _FOOT_SLOT[c[3] + 1] < 0 for c in points)

    def touching_links(self) -> list[str]:
        """Names of the non-foot links touching the ground after the last step (``"base_link"``
        for the base), sorted; empty when only feet touch (fall analysis)."""
        cid = self._check_open()
        points = p.getContactPoints(bodyA=self._robot, bodyB=self._plane, physicsClientId=cid)
        links = {c[3] for c in points if c[9] > 0.0 and _FOOT_SLOT[c[3] + 1] < 0}
        names = [p.getJointInfo(self._robot, i, physicsClientId=cid)[12].decode() if i >= 0 else "base_link"
                 for i in links]
        return sorted(names)

    def render(
        self,
        width: int = 320,
        height: int = 240,
        target=None,
        distance: float = 1.0,
        yaw: float = 45.0,
        pitch: float = -25.0,
        fov: float = 60.0,
    ) -> np.ndarray:
        """RGB image from a camera looking at ``target`` (software renderer, works headless).

        :param width: image width (px).
        :param height: image height (px).
        :param target: (3,) point the camera looks at; default the base position, so the
            camera follows the robot.
        :param distance: camera distance to the target (m).
        :param yaw: camera yaw (deg).
        :param pitch: camera pitch (deg, negative looks down).
        :param fov: vertical field of view (deg).
        :returns: (height, width, 3) uint8 array.
        """
        cid = self._check_open()
        if int(width) <= 0 or int(height) <= 0:
            raise ValueError(f"width and height must be positive, got {width}x{height}")
        if target is None:
            target = p.getBasePositionAndOrientation(self._robot, physicsClientId=cid)[0]
        view = p.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=list(map(float, target)),
            distance=float(distance),
            yaw=float(yaw),
            pitch=float(pitch),
            roll=0.0,
            upAxisIndex=2,
            physicsClientId=cid,
        )
        proj = p.computeProjectionMatrixFOV(
            fov=float(fov), aspect=width / height, nearVal=0.01, farVal=20.0, physicsClientId=cid
        )
        _, _, rgba, _, _ = p.getCameraImage(
            int(width),
            int(height),
            view,
            proj,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=cid,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(int(height), int(width), 4)[..., :3].copy()

    # ------------------------------------------------------------------ lifetime
    def _check_open(self) -> int:
        if self._client < 0:
            raise RuntimeError("Solo12Sim is closed")
        return self._client

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        cid, self._client = getattr(self, "_client", -1), -1
        if cid >= 0 and p is not None:
            try:
                p.disconnect(physicsClientId=cid)
            except Exception:  # already gone (e.g. GUI window closed by the user)
                pass

    def __enter__(self) -> "Solo12Sim":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        # At interpreter shutdown module globals may already be None; never raise here.
        try:
            self.close()
        except Exception:
            pass
