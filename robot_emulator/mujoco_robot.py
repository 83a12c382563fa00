"""Shared machinery of the MuJoCo robot emulators (libfranka torque-mode semantics).

One :meth:`MujocoRobot.step` is one 1 ms control period:

1. check the user torque (finite, shape) — a bad command raises and changes nothing;
2. clip it to ``±τmax`` and (if set) its change to ``τ̇max · Δt`` from the last applied torque;
3. add the robot's own gravity compensation ``g(q)`` on the arm joints (gravity only, exact
   at the current configuration: ``mj_rne`` on a scratch ``MjData`` with zero velocity, fed
   the body inertias and motion axes that the last ``mj_step1`` computed at this ``q``);
4. ``mj_step2`` (actuation, constraint solve, integration), then read the robot–environment
   contact forces from the ``efc`` arrays (see :mod:`robot_emulator.contact`);
5. ``mj_step1`` at the new state (kinematics, collisions), then fill the state.

``mj_step1``/``mj_step2`` split one ``mj_step`` so the state read after a step is fresh
(``q``, ``dq`` and the flange pose belong to the same instant) without a second
``mj_forward``. The external torque follows libfranka's ``tau_ext_hat_filtered``: the
negated generalized contact force (robot-on-environment positive), low-pass filtered.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from rabic_contract.errors import ParameterError
from rabic_contract.limits import TorqueLimiter
from rabic_contract.robot import RobotMeta, RobotState, model_hash
from robot_emulator.contact import ContactForces
from robot_emulator.scenes import FLOOR_GEOM, OBSTACLE_BODY

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class RobotSpec:
    """What a concrete emulator tells the shared machinery. Tuples are in command order.

    Attributes:
        robot_id: id used in key expressions.
        model_name: ``"fr3"`` or ``"wmm"``.
        scene_name: scene label reported in the meta.
        joint_names: MuJoCo joint names, command order.
        actuator_names: MuJoCo actuator names, same order (ids must be 0..dof-1).
        tau_max_Nm: torque limits [Nm].
        tau_rate_max_Nm_per_s: torque-rate limits [Nm/s]; ``inf`` = none.
        q_min_rad, q_max_rad: position limits [rad] (``±inf`` for wheels).
        dq_max_rad_per_s: velocity limits [rad/s] (reported, not enforced).
        q_nominal_rad: default initial position [rad].
        gravity_compensated: per joint, whether the robot adds ``g(q)`` to the command.
        robot_root_body: every body in this body's subtree belongs to the robot.
        arm_base_body: the flange pose is reported in this body's frame.
        ee_site: flange site name.
        tau_ext_cutoff_Hz: cutoff of the first-order low-pass on ``tau_ext`` [Hz].
        brake_gain: brake damping κ as a fraction of the per-step dead-beat gain, in
            (0, 2/dof) (see :meth:`MujocoRobot.brake`).
    """

    robot_id: str
    model_name: str
    scene_name: str
    joint_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    tau_max_Nm: tuple[float, ...]
    tau_rate_max_Nm_per_s: tuple[float, ...]
    q_min_rad: tuple[float, ...]
    q_max_rad: tuple[float, ...]
    dq_max_rad_per_s: tuple[float, ...]
    q_nominal_rad: tuple[float, ...]
    gravity_compensated: tuple[bool, ...]
    robot_root_body: str
    arm_base_body: str
    ee_site: str
    tau_ext_cutoff_Hz: float = 30.0
    brake_gain: float = 0.2

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        for name in (
            "actuator_names",
            "tau_max_Nm",
            "tau_rate_max_Nm_per_s",
            "q_min_rad",
            "q_max_rad",
            "dq_max_rad_per_s",
            "q_nominal_rad",
            "gravity_compensated",
        ):
            if len(getattr(self, name)) != n:
                raise ParameterError(name, f"length {len(getattr(self, name))}", f"length {n}")
        if not (math.isfinite(self.tau_ext_cutoff_Hz) and 0 < self.tau_ext_cutoff_Hz <= 500):
            raise ParameterError("tau_ext_cutoff_Hz", f"got {self.tau_ext_cutoff_Hz!r}", "0 < f <= 500 [Hz]")
        if not (math.isfinite(self.brake_gain) and 0 < self.brake_gain < 2 / n):
            raise ParameterError("brake_gain", f"got {self.brake_gain!r}", f"0 < κ < 2/{n}")
        if not self.robot_id:
            raise ParameterError("robot_id", "empty", "a non-empty id")


def _subtree(model: mujoco.MjModel, root: int) -> set[int]:
    bodies = {root}
    for b in range(root + 1, model.nbody):  # children come after parents in MuJoCo
        if int(model.body_parentid[b]) in bodies:
            bodies.add(b)
    return bodies


def _joint_view(buffer: FloatArray, idx: NDArray[np.intp]) -> FloatArray | None:
    """A slice view of ``buffer[idx]`` if ``idx`` is contiguous, else None."""
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return buffer[int(idx[0]) : int(idx[0]) + idx.size]
    return None


def _gather(view: FloatArray | None, buffer: FloatArray, idx: NDArray[np.intp], out: FloatArray) -> None:
    if view is not None:
        out[...] = view  # a slice assignment: cheaper than np.copyto on a few values
    else:
        np.take(buffer, idx, out=out)


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    """The id of ``name``; a missing name is an error that lists the names of that kind."""
    i = int(mujoco.mj_name2id(model, obj, name))
    if i < 0:
        counts = {
            mujoco.mjtObj.mjOBJ_JOINT: model.njnt,
            mujoco.mjtObj.mjOBJ_ACTUATOR: model.nu,
            mujoco.mjtObj.mjOBJ_BODY: model.nbody,
            mujoco.mjtObj.mjOBJ_SITE: model.nsite,
            mujoco.mjtObj.mjOBJ_GEOM: model.ngeom,
        }
        names = [mujoco.mj_id2name(model, obj, k) for k in range(counts.get(obj, 0))]
        kind = obj.name.removeprefix("mjOBJ_").lower()
        raise ParameterError(
            "name",
            f"no {kind} named {name!r} in the model",
            ", ".join(repr(n) for n in names if n) or f"(the model has no named {kind})",
        )
    return i


class MujocoRobot:
    """A MuJoCo model driven like a torque-controlled Franka; base of the emulators.

    Implements :class:`rabic_contract.robot.RobotBackend`. Subclasses may override
    :meth:`_place_initial` (initial state beyond the commanded joints) and
    :meth:`_map_external` (generalized contact force to command-joint torque).
    """

    def __init__(self, xml: str, spec: RobotSpec, scene_params: Any = None) -> None:
        """Compile the model and set up buffers.

        Args:
            xml: complete MJCF text (dense Jacobian, 1 ms timestep).
            spec: joint order, limits and options.
            scene_params: the scene's parameters (a dataclass), reported by :meth:`describe`.
        """
        self._spec = spec
        self._xml = xml
        self.scene_params = scene_params
        m = mujoco.MjModel.from_xml_string(xml)
        self._m = m
        self._d = mujoco.MjData(m)
        self._grav_data = mujoco.MjData(m)  # scratch for g(q): qvel, cvel, cdof_dot stay zero
        self.dof = len(spec.joint_names)
        self._dt = float(m.opt.timestep)
        self._index_joints()
        self._index_contacts()
        self._state_buffers()
        self._views()
        self._meta = self._describe_robot()
        self._bind()
        self.reset()

    def _index_joints(self) -> None:
        """qpos/qvel addresses of the commanded joints (command order), their actuators
        (ids 0..dof-1), and which joints get gravity compensation."""
        m, spec = self._m, self._spec
        jids = [_id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in spec.joint_names]
        self._qadr = np.array([m.jnt_qposadr[j] for j in jids], dtype=np.intp)
        self._vadr = np.array([m.jnt_dofadr[j] for j in jids], dtype=np.intp)
        aids = [_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in spec.actuator_names]
        if aids != list(range(self.dof)) or m.nu != self.dof:
            raise ParameterError("actuator_names", f"ids {aids}", "ids 0..dof-1 in command order")
        self._grav_mask = np.array(spec.gravity_compensated, dtype=np.float64)
        self._any_grav = bool(self._grav_mask.any())
        self._ones = np.ones(self.dof)
        if self._grav_mask.all():
            self._grav_mask = self._ones  # identity: lets _gravity skip the multiply
        self._cmd_rows = np.arange(self.dof)

    def _index_contacts(self) -> None:
        """Which geoms are the robot's, the floor and the obstacle: the contact forces read
        after each step (:class:`~robot_emulator.contact.ContactForces`)."""
        m = self._m
        root = _id(m, mujoco.mjtObj.mjOBJ_BODY, self._spec.robot_root_body)
        self._robot_bodies = frozenset(_subtree(m, root))
        robot_geoms = np.array([int(b) in self._robot_bodies for b in m.geom_bodyid], dtype=bool)
        floor = np.zeros(m.ngeom, dtype=bool)
        floor_id = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM))
        if floor_id >= 0:
            floor[floor_id] = True
        self._robot_geom_mask = robot_geoms
        obstacle = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, OBSTACLE_BODY))
        self._obstacle = obstacle if obstacle >= 0 else None
        tracked = np.asarray(m.geom_bodyid) == obstacle if obstacle >= 0 else None
        self._contacts = ContactForces(m, robot_geoms, floor, tracked)
        self._obstacle_pos0 = np.zeros(3)
        self._obstacle_disp = np.zeros(3)
        self._obstacle_min_half_m = 0.0
        self._obstacle_z_min_m = 0.0  # "on its support" while its centre stays above
        if self._obstacle is not None:
            g = int(m.body_geomadr[self._obstacle])
            self._obstacle_min_half_m = float(np.min(m.geom_size[g]))

    def _state_buffers(self) -> None:
        """The state and the per-step buffers.

        The state's joint arrays are the rows of one (5, dof) array (q, dq, tau_cmd,
        tau_measured, tau_ext: a logger copies them in one go); the applied and the measured
        torque are written straight into theirs (a rejected command raises before either is
        touched).
        """
        spec, n, nv = self._spec, self.dof, self._m.nv
        rows = np.zeros((5, n))
        self._state = RobotState(
            dof=n,
            q_rad=rows[0],
            dq_rad_per_s=rows[1],
            tau_cmd_Nm=rows[2],
            tau_measured_Nm=rows[3],
            tau_ext_Nm=rows[4],
        )
        self._limiter = TorqueLimiter(
            np.array(spec.tau_max_Nm),
            np.array(spec.tau_rate_max_Nm_per_s),
            self._dt,
            last_Nm=self._state.tau_cmd_Nm,
        )
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * spec.tau_ext_cutoff_Hz * self._dt)
        self._decay = 1.0 - self._alpha
        self._neg_alpha = -self._alpha
        # Steps of zero-input decay after which tau_ext is set to exactly 0: by then it is
        # below 1e-15 of its value at the contact's end, far under an FR3's torque
        # resolution. Without this the decay never reaches 0 but sticks at the smallest
        # subnormals (5e-324 * 0.83 rounds back to 5e-324): every later step multiplies
        # subnormals, and a chart of them gets a NaN y range in uPlot (soak n's tau_ext).
        self._decay_steps = max(1, math.ceil(math.log(1e-15) / math.log(self._decay)))
        self._decay_left = 0  # steps of decay left; 0: tau_ext is all zero, nothing to do
        self._tau_cmd = self._state.tau_cmd_Nm  # also the limiter's last_Nm
        self._tau_meas = self._state.tau_measured_Nm
        self._grav = np.zeros(n)
        self._ext_raw = np.zeros(n)
        self._ext_tmp = np.zeros(n)
        self._rne = np.zeros(nv)
        self._rne_view = _joint_view(self._rne, self._vadr)
        self._qfrc_view = _joint_view(self._contacts.qfrc_env, self._vadr)
        self._brake_rhs = np.zeros((n, nv))
        self._brake_rhs[self._cmd_rows, self._vadr] = 1.0
        self._brake_sol = np.zeros((n, nv))
        self._brake_D = np.zeros(n)

    def _views(self) -> None:
        """Fixed-size views into MjData (its buffers never move): control, the gravity
        scratch's inputs, the commanded joints, and the flange pose in the arm base."""
        m, d, spec = self._m, self._d, self._spec
        self._ctrl = d.ctrl
        gd = self._grav_data
        self._grav_copies = ((gd.cinert, d.cinert), (gd.cdof, d.cdof))  # (scratch, live) pairs
        self._q_view = _joint_view(d.qpos, self._qadr)
        self._dq_view = _joint_view(d.qvel, self._vadr)
        self._arm_base = _id(m, mujoco.mjtObj.mjOBJ_BODY, spec.arm_base_body)
        site = _id(m, mujoco.mjtObj.mjOBJ_SITE, spec.ee_site)
        self._R0T = d.xmat[self._arm_base].reshape(3, 3).T
        self._p0 = d.xpos[self._arm_base]
        self._Rs = d.site_xmat[site].reshape(3, 3)
        self._ps = d.site_xpos[site]
        # flange pose in the arm base: R0ᵀ [Rs | ps − p0] in one product, into the top 3 rows
        # of the column-major 4x4 pose_ee
        self._pose_rhs = np.zeros((3, 4))
        self._pose_rhs_R = self._pose_rhs[:, :3]
        self._pose_rhs_p = self._pose_rhs[:, 3]
        self._pose_top = self._state.pose_ee.reshape(4, 4).T[:3]
        self._pose_R = self._pose_top[:, :3]
        self._pose_p = self._pose_top[:, 3]
        # an arm base welded to the world at the origin, unrotated: pose = [Rs | ps] itself
        self._base_is_world = False

    def _describe_robot(self) -> RobotMeta:
        """The ``meta`` the robot serves."""
        spec = self._spec
        return RobotMeta(
            robot_id=spec.robot_id,
            model=spec.model_name,
            joint_names=spec.joint_names,
            tau_max_Nm=spec.tau_max_Nm,
            tau_rate_max_Nm_per_s=spec.tau_rate_max_Nm_per_s,
            q_min_rad=spec.q_min_rad,
            q_max_rad=spec.q_max_rad,
            dq_max_rad_per_s=spec.dq_max_rad_per_s,
            period_ns=round(self._dt * 1e9),
            gravity_compensated=self._any_grav,
            model_hash=model_hash(self._xml),
            scene=spec.scene_name,
        )

    # ----------------------------------------------------------------- properties

    @property
    def meta(self) -> RobotMeta:
        """Static description."""
        return self._meta

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled model (read-only use: e.g. a 3D viewer)."""
        return self._m

    @property
    def data(self) -> mujoco.MjData:
        """The live simulation data (read-only use)."""
        return self._d

    @property
    def xml(self) -> str:
        """The MJCF text the model was compiled from."""
        return self._xml

    @property
    def robot_geom_ids(self) -> tuple[int, ...]:
        """Ids of the geoms that belong to the robot."""
        return tuple(int(i) for i in np.flatnonzero(self._robot_geom_mask))

    def robot_geom_names(self) -> tuple[str, ...]:
        """Names of the geoms that belong to the robot."""
        return tuple(self._m.geom(i).name for i in self.robot_geom_ids)

    # ----------------------------------------------------------------- backend API

    def reset(self, q0: FloatArray | None = None, dq0: FloatArray | None = None) -> RobotState:
        """Put the robot in its initial state; deterministic.

        Args:
            q0: joint positions [rad], shape (dof,); default: the nominal pose.
            dq0: joint velocities [rad/s], shape (dof,); default: zero.

        Returns:
            The state (owned by the backend; copy to keep).

        Raises:
            ParameterError: on a wrong shape or non-finite values.
        """
        q = np.array(self._spec.q_nominal_rad) if q0 is None else self._checked("q0", q0)
        dq = np.zeros(self.dof) if dq0 is None else self._checked("dq0", dq0)
        m, d = self._m, self._d
        mujoco.mj_resetData(m, d)
        mujoco.mj_resetData(m, self._grav_data)
        self._place_initial(q, dq)
        self._limiter.reset()
        self._state.tau_ext_Nm.fill(0.0)
        self._decay_left = 0
        self._tau_cmd.fill(0.0)
        self._tau_meas.fill(0.0)
        self._state.tick = 0
        self._state.contact_force_N = 0.0
        mujoco.mj_step1(m, d)
        self._base_is_world = bool(
            int(m.body_weldid[self._arm_base]) == 0
            and np.array_equal(d.xmat[self._arm_base], np.eye(3).ravel())
            and not np.any(d.xpos[self._arm_base])
        )
        if self._obstacle is not None:
            np.copyto(self._obstacle_pos0, d.xpos[self._obstacle])
            self._obstacle_z_min_m = float(self._obstacle_pos0[2] - 0.5 * self._obstacle_min_half_m)
        self._fill_state(limited=False)
        return self._state

    def state(self) -> RobotState:
        """The current state (owned by the backend; copy to keep)."""
        return self._state

    def step(self, tau_Nm: FloatArray) -> RobotState:
        """Apply the user torque for one period (robot adds gravity compensation).

        Args:
            tau_Nm: desired joint torque without gravity [Nm], shape (dof,).

        Returns:
            The new state (owned by the backend; copy to keep).

        Raises:
            ParameterError: (a ``ValueError``) on a wrong shape or non-finite entries;
                nothing is changed then.
        """
        self._limiter.check_and_limit(tau_Nm)  # into self._tau_cmd, its last_Nm
        limited = self._limiter.any_limited
        self._advance(self._grav_mask if self._any_grav else None)
        self._state.tick += 1
        self._fill_state(limited)
        return self._state

    def brake(self) -> RobotState:
        """One period of safe stop: joint damping ``−D q̇`` (clipped) plus gravity comp.

        ``D_i = κ / (Δt (M⁻¹)_ii)`` at the current configuration (κ = ``brake_gain``). The
        explicit damping is stable if the eigenvalues of ``Δt D M⁻¹`` stay below 2; they are
        bounded by its trace, ``dof · κ``, hence κ < 2/dof (default 0.2: at most 1.8 for 9
        joints), light wrist joints and wheels included. Gravity compensation is applied to
        all arm joints even if the robot otherwise runs without it: a stop must hold the arm.

        Returns:
            The new state (owned by the backend; copy to keep).
        """
        m, d = self._m, self._d
        mujoco.mj_solveM(m, d, self._brake_sol, self._brake_rhs)
        inv_diag = self._brake_sol[self._cmd_rows, self._vadr]
        np.divide(self._spec.brake_gain / self._dt, inv_diag, out=self._brake_D)
        _gather(self._dq_view, d.qvel, self._vadr, self._tau_cmd)
        np.multiply(self._tau_cmd, self._brake_D, out=self._tau_cmd)
        np.negative(self._tau_cmd, out=self._tau_cmd)
        tau_max = self._limiter.tau_max_Nm
        np.clip(self._tau_cmd, -tau_max, tau_max, out=self._tau_cmd)
        self._limiter.set_last(self._tau_cmd)
        self._advance(self._brake_grav_mask())
        self._state.tick += 1
        self._fill_state(limited=False)
        return self._state

    def describe(self) -> dict[str, Any]:
        """What a run's metrics should record about the robot and its scene."""
        params = self.scene_params
        out: dict[str, Any] = {
            "gravity_compensated_joints": [
                name
                for name, g in zip(self._spec.joint_names, self._spec.gravity_compensated, strict=True)
                if g
            ],
        }
        if params is not None and dataclasses.is_dataclass(params) and not isinstance(params, type):
            out["scene_params"] = dataclasses.asdict(params)
        return out

    def scene_observation(self) -> dict[str, Any]:
        """Scene quantities for metrics.

        Returns:
            ``contact_force_N`` always; with an obstacle also ``box_pos_m`` (3 floats [m]),
            ``box_quat`` (w, x, y, z), ``box_tilt_deg`` (box z axis vs world z [deg]),
            ``box_on_support`` (centre not dropped by more than half its smallest half-size),
            ``box_displacement_m`` (distance from its initial position [m]),
            ``box_contact_force_N`` (robot–box contact force only [N]).
        """
        obs: dict[str, Any] = {"contact_force_N": float(self._state.contact_force_N)}
        if self._obstacle is None:
            return obs
        d = self._d
        b = self._obstacle
        pos = d.xpos[b]
        cos_tilt = float(d.xmat[b, 8])
        if cos_tilt == cos_tilt:  # clip to [-1, 1] (NaN passes)
            cos_tilt = min(1.0, max(-1.0, cos_tilt))
        disp = self._obstacle_disp
        np.subtract(pos, self._obstacle_pos0, out=disp)
        pos_m = pos.tolist()
        obs.update(
            box_pos_m=pos_m,
            box_quat=d.xquat[b].tolist(),
            box_tilt_deg=math.degrees(math.acos(cos_tilt)),
            box_on_support=bool(pos_m[2] >= self._obstacle_z_min_m),
            box_displacement_m=math.sqrt(float(disp.dot(disp))),  # = np.linalg.norm(disp)
            box_contact_force_N=self._contacts.tracked_force_N,
        )
        return obs

    def close(self) -> None:
        """Nothing to release (MuJoCo memory goes with the object)."""

    # ----------------------------------------------------------------- hooks

    def _bind(self) -> None:
        """Look up subclass-specific ids in ``self._m``/``self._d`` (before the first reset)."""

    def _place_initial(self, q: FloatArray, dq: FloatArray) -> None:
        """Write the initial joint state into ``self._d`` (after ``mj_resetData``)."""
        self._d.qpos[self._qadr] = q
        self._d.qvel[self._vadr] = dq

    def _map_external(self, qfrc_env: FloatArray, out: FloatArray) -> None:
        """Generalized force of the environment on the robot -> command joints [Nm].

        Args:
            qfrc_env: shape (nv,).
            out: shape (dof,).
        """
        if qfrc_env is self._contacts.qfrc_env and self._qfrc_view is not None:
            out[...] = self._qfrc_view  # contiguous joints: a slice copy, cheaper than take
        else:
            np.take(qfrc_env, self._vadr, out=out)

    def _brake_grav_mask(self) -> FloatArray:
        """Joints that get gravity compensation while braking (default: as in ``step``)."""
        return self._grav_mask

    # ----------------------------------------------------------------- internals

    def _checked(self, name: str, x: FloatArray) -> FloatArray:
        a = np.asarray(x, dtype=np.float64)
        if a.shape != (self.dof,) or not np.all(np.isfinite(a)):
            raise ParameterError(name, f"shape {a.shape}", f"finite floats, shape ({self.dof},)")
        return a.copy()

    def _gravity(self, mask: FloatArray) -> FloatArray:
        """Gravity torque at the current ``q`` on the joints in ``mask`` [Nm], shape (dof,).

        ``mj_rne`` without acceleration reads only ``cinert``, ``cdof`` (position-dependent,
        computed by the last ``mj_step1`` at the current ``q``: copied in, which gives the
        same numbers as running ``mj_kinematics`` and ``mj_comPos`` on the scratch data) and
        ``qvel``, ``cvel``, ``cdof_dot``, which stay zero in the scratch data.

        Returns:
            An internal buffer (a view of the ``mj_rne`` result when no gather is needed).
        """
        (cinert, cinert_live), (cdof, cdof_live) = self._grav_copies
        cinert[...] = cinert_live
        cdof[...] = cdof_live
        mujoco.mj_rne(self._m, self._grav_data, 0, self._rne)
        if mask is self._ones and self._rne_view is not None:
            return self._rne_view
        _gather(self._rne_view, self._rne, self._vadr, self._grav)
        if mask is not self._ones:
            np.multiply(self._grav, mask, out=self._grav)
        return self._grav

    def _advance(self, gravity_mask: FloatArray | None) -> None:
        """Apply ``self._tau_cmd`` (+ gravity on ``gravity_mask``) for one step."""
        m, d = self._m, self._d
        if gravity_mask is not None:
            np.add(self._tau_cmd, self._gravity(gravity_mask), out=self._tau_meas)
        else:
            self._tau_meas[...] = self._tau_cmd
        self._ctrl[...] = self._tau_meas
        mujoco.mj_step2(m, d)
        st = self._state
        contacts = self._contacts
        st.contact_force_N = contacts.update(d)
        ext = st.tau_ext_Nm
        if contacts.n_contacts:
            # first-order low-pass of −(mapped force): ext += α ((−raw) − ext), computed as
            # ext += (raw + ext) (−α) (the same numbers: negation is exact)
            raw, tmp = self._ext_raw, self._ext_tmp
            self._map_external(contacts.qfrc_env, raw)
            np.add(raw, ext, out=tmp)
            tmp *= self._neg_alpha
            ext += tmp
            self._decay_left = self._decay_steps
        elif self._decay_left:  # same first-order filter with a zero input, then exactly 0
            self._decay_left -= 1
            if self._decay_left:
                ext *= self._decay
            else:
                ext.fill(0.0)
        mujoco.mj_step1(m, d)

    def _fill_state(self, limited: bool) -> None:
        d, st = self._d, self._state
        st.time_s = d.time
        if self._q_view is not None and self._dq_view is not None:
            st.q_rad[...] = self._q_view
            st.dq_rad_per_s[...] = self._dq_view
        else:
            _gather(self._q_view, d.qpos, self._qadr, st.q_rad)
            _gather(self._dq_view, d.qvel, self._vadr, st.dq_rad_per_s)
        # st.tau_cmd_Nm and st.tau_measured_Nm are self._tau_cmd and self._tau_meas
        if self._base_is_world:
            self._pose_R[...] = self._Rs
            self._pose_p[...] = self._ps
        else:
            self._pose_rhs_R[...] = self._Rs
            np.subtract(self._ps, self._p0, out=self._pose_rhs_p)
            np.matmul(self._R0T, self._pose_rhs, out=self._pose_top)
        st.torque_limited = limited
        st.mode = "move"
        st.reflex = False
        st.success_rate = 1.0
