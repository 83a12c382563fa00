"""Robot–environment contact forces read from MuJoCo's constraint arrays.

For every contact between a robot geom and a non-floor environment geom, the rows of the
dense constraint Jacobian ``efc_J`` and the solved forces ``efc_force`` give the
generalized force the environment applies to the system, ``Σ efc_J[row]ᵀ efc_force[row]``.
Its entries at the robot's dofs are what the robot feels. ``qfrc_constraint`` is not used:
it also holds joint friction and limit rows. Floor contacts (wheels, casters, the arm's
base) and robot self-contacts are skipped.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from rabic_contract.errors import ParameterError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class ContactForces:
    """Generalized and Cartesian contact forces between the robot and its environment.

    Call :meth:`update` right after the constraint solver ran (after ``mj_step2`` or
    ``mj_forward``), before the next collision pass overwrites the ``efc`` arrays.

    Attributes:
        qfrc_env: generalized force of the environment on the system [N, Nm], shape (nv,);
            only the robot's entries are meaningful.
        force_on_env_N: summed force the robot applies to the environment, world frame [N],
            shape (3,).
        force_on_tracked_N: the part of ``force_on_env_N`` applied to the tracked geoms [N],
            shape (3,).
        n_contacts: number of robot–environment contacts found.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        robot_geoms: BoolArray,
        excluded_geoms: BoolArray,
        tracked_geoms: BoolArray | None = None,
    ) -> None:
        """Set up buffers.

        Args:
            model: compiled model; must use the dense constraint Jacobian.
            robot_geoms: True for geoms of the robot, shape (ngeom,).
            excluded_geoms: True for environment geoms to ignore (the floor), shape (ngeom,).
            tracked_geoms: environment geoms whose contact force with the robot is also
                summed on its own (e.g. the obstacle box), shape (ngeom,).
        """
        if mujoco.mj_isSparse(model):
            raise ParameterError("model.opt.jacobian", "sparse", 'dense (jacobian="dense")')
        if robot_geoms.shape != (model.ngeom,) or excluded_geoms.shape != (model.ngeom,):
            raise ParameterError("robot_geoms", "wrong shape", f"shape ({model.ngeom},)")
        self._model = model
        self._nv = model.nv
        robot = robot_geoms.astype(bool)
        env = ~robot & ~excluded_geoms.astype(bool)
        self._robot: list[bool] = robot.tolist()
        # relevant[g1][g2]: one robot geom and one non-excluded environment geom. Nested
        # lists: testing a handful of Python int pairs is cheaper than numpy fancy indexing.
        relevant = (robot[:, None] & env[None, :]) | (env[:, None] & robot[None, :])
        self._relevant: list[list[bool]] = relevant.tolist()
        self.qfrc_env = np.zeros(model.nv)
        self.force_on_env_N = np.zeros(3)
        self.force_on_tracked_N = np.zeros(3)
        self.n_contacts = 0
        ngeom = model.ngeom
        tracked = np.zeros(ngeom, dtype=bool) if tracked_geoms is None else tracked_geoms
        self._tracked = (tracked.astype(bool) & env).tolist()
        self._tmp_nv = np.zeros(model.nv)
        self._f6 = np.zeros(6)
        self._f6_xyz = self._f6[:3]
        self._f3 = np.zeros(3)
        # elliptic cones: a contact's force in its frame is its efc_force rows themselves
        # (what mj_contactForce copies), the first three being normal, tangent1, tangent2
        self._elliptic = not mujoco.mj_isPyramidal(model)

    def update(self, data: mujoco.MjData) -> float:
        """Recompute the forces from the current constraint arrays.

        Args:
            data: simulation data after the constraint solver.

        Returns:
            Magnitude of the summed robot–environment contact force [N].
        """
        if self.n_contacts:  # only an update that found contacts leaves non-zero sums
            self.qfrc_env.fill(0.0)
            self.force_on_env_N.fill(0.0)
            self.force_on_tracked_N.fill(0.0)
            self.n_contacts = 0
        if data.ncon == 0:
            return 0.0
        contacts = data.contact
        pairs = contacts.geom.tolist()  # [[geom1, geom2], ...]
        relevant = self._relevant
        for g1, g2 in pairs:
            if relevant[g1][g2]:
                break
        else:  # the common case: no robot-environment contact
            return 0.0
        hits = [i for i, (g1, g2) in enumerate(pairs) if relevant[g1][g2]]
        nv = self._nv
        efc_J = data.efc_J
        efc_force = data.efc_force
        addresses = contacts.efc_address
        dims = contacts.dim
        frames = contacts.frame
        robot, tracked = self._robot, self._tracked
        f3, tmp, total = self._f3, self._tmp_nv, self.force_on_env_N
        for i in hits:
            adr = int(addresses[i])
            if adr < 0:  # contact not included in the constraint set
                continue
            dim = int(dims[i])
            end = adr + dim
            np.dot(efc_force[adr:end], efc_J[adr * nv : end * nv].reshape(dim, nv), out=tmp)
            self.qfrc_env += tmp
            if self._elliptic and dim >= 3:
                f_xyz = efc_force[adr : adr + 3]
            else:
                mujoco.mj_contactForce(self._model, data, i, self._f6)
                f_xyz = self._f6_xyz
            # frame rows: normal (geom1 -> geom2), tangent1, tangent2; f = force on geom2.
            # If the robot is geom1, the environment (geom2) gets +f, else -f.
            np.dot(f_xyz, frames[i].reshape(3, 3), out=f3)
            g1, g2 = pairs[i]
            if robot[g1]:
                env_geom = g2
            else:
                np.negative(f3, out=f3)
                env_geom = g1
            total += f3  # f3 is now the force on the environment geom
            if tracked[env_geom]:
                self.force_on_tracked_N += f3
            self.n_contacts += 1
        return math.sqrt(total[0] * total[0] + total[1] * total[1] + total[2] * total[2])

    @property
    def tracked_force_N(self) -> float:
        """Magnitude of :attr:`force_on_tracked_N` [N]."""
        f = self.force_on_tracked_N
        return math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
