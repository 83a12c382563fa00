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
        self._robot = robot.copy()
        # relevant[g1, g2]: one robot geom and one non-excluded environment geom.
        self._relevant = (robot[:, None] & env[None, :]) | (env[:, None] & robot[None, :])
        self.qfrc_env = np.zeros(model.nv)
        self.force_on_env_N = np.zeros(3)
        self.force_on_tracked_N = np.zeros(3)
        self.n_contacts = 0
        ngeom = model.ngeom
        tracked = np.zeros(ngeom, dtype=bool) if tracked_geoms is None else tracked_geoms
        self._tracked = (tracked.astype(bool) & env).tolist()
        self._tmp_nv = np.zeros(model.nv)
        self._f6 = np.zeros(6)
        self._f3 = np.zeros(3)

    def update(self, data: mujoco.MjData) -> float:
        """Recompute the forces from the current constraint arrays.

        Args:
            data: simulation data after the constraint solver.

        Returns:
            Magnitude of the summed robot–environment contact force [N].
        """
        self.qfrc_env.fill(0.0)
        self.force_on_env_N.fill(0.0)
        self.force_on_tracked_N.fill(0.0)
        self.n_contacts = 0
        ncon = data.ncon
        if ncon == 0:
            return 0.0
        contacts = data.contact
        g1 = contacts.geom1
        g2 = contacts.geom2
        relevant = self._relevant[g1, g2]
        if not relevant.any():
            return 0.0
        nv = self._nv
        efc_J = data.efc_J[: data.nefc * nv].reshape(data.nefc, nv)
        efc_force = data.efc_force
        addresses = contacts.efc_address.tolist()
        dims = contacts.dim.tolist()
        frames = contacts.frame
        robot_is_g1 = self._robot[g1].tolist()
        f3, tmp, total = self._f3, self._tmp_nv, self.force_on_env_N
        for i in relevant.nonzero()[0].tolist():
            adr = addresses[i]
            if adr < 0:  # contact not included in the constraint set
                continue
            end = adr + dims[i]
            np.dot(efc_force[adr:end], efc_J[adr:end], out=tmp)
            self.qfrc_env += tmp
            mujoco.mj_contactForce(self._model, data, i, self._f6)
            # frame rows: normal (geom1 -> geom2), tangent1, tangent2; f6 = force on geom2.
            # If the robot is geom1, the environment (geom2) gets +f, else -f.
            np.dot(self._f6[:3], frames[i].reshape(3, 3), out=f3)
            if robot_is_g1[i]:
                env_geom = int(g2[i])
            else:
                np.negative(f3, out=f3)
                env_geom = int(g1[i])
            total += f3  # f3 is now the force on the environment geom
            if self._tracked[env_geom]:
                self.force_on_tracked_N += f3
            self.n_contacts += 1
        return math.sqrt(total[0] * total[0] + total[1] * total[1] + total[2] * total[2])

    @property
    def tracked_force_N(self) -> float:
        """Magnitude of :attr:`force_on_tracked_N` [N]."""
        f = self.force_on_tracked_N
        return math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
