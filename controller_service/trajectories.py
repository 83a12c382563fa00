"""Desired joint trajectories θd(t) with analytic first and second derivatives.

Each joint follows ``offset + amplitude · sin(ω t) · s(t)`` where ``s ≡ 1`` or, for a
smooth start, ``s(t) = 1 − e^(−ωt)(1 + ωt)`` (the paper's FR3 trajectory).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rabic_contract.errors import ParameterError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SineTrajectory:
    """Per-joint sinusoid, optionally with the smooth start of the paper's FR3 sweep.

    Attributes:
        name: trajectory name.
        offset_rad: constant part per joint [rad].
        amplitude_rad: sine amplitude per joint [rad].
        omega_rad_per_s: angular frequency per joint [rad/s].
        smooth_start: per joint, multiply by ``1 − e^(−ωt)(1 + ωt)``.
    """

    name: str
    offset_rad: tuple[float, ...]
    amplitude_rad: tuple[float, ...]
    omega_rad_per_s: tuple[float, ...]
    smooth_start: tuple[bool, ...]

    def __post_init__(self) -> None:
        n = len(self.offset_rad)
        for field_name in ("amplitude_rad", "omega_rad_per_s", "smooth_start"):
            if len(getattr(self, field_name)) != n:
                raise ParameterError(field_name, f"has {len(getattr(self, field_name))}", f"{n}")
        for i, v in enumerate((*self.offset_rad, *self.amplitude_rad, *self.omega_rad_per_s)):
            if not math.isfinite(v):
                raise ParameterError("trajectory", f"value {i} is {v}", "finite numbers")

    @property
    def dof(self) -> int:
        """Number of joints."""
        return len(self.offset_rad)

    def positions(self, t_s: FloatArray | Sequence[float]) -> FloatArray:
        """θd at each of the times ``t_s`` [s], shape (len(t_s), dof) [rad] (for analysis,
        not the loop: it evaluates time by time)."""
        times = np.asarray(t_s, dtype=np.float64).ravel()
        ev = self.evaluator()
        out = np.zeros((times.size, self.dof))
        for i, t in enumerate(times.tolist()):
            ev.evaluate(t)
            out[i] = ev.q
        return out

    def evaluator(self, out: FloatArray | None = None) -> TrajectoryEvaluator:
        """A stateful evaluator with its own output buffers (one per control loop).

        Args:
            out: array of shape (3, dof) to evaluate into (default: a new one).
        """
        return TrajectoryEvaluator(self, out)


class TrajectoryEvaluator:
    """Evaluates a :class:`SineTrajectory` into one preallocated (3, dof) buffer.

    Attributes:
        out: rows θd, θ̇d, θ̈d of the last :meth:`evaluate` call, shape (3, dof).
        q, dq, ddq: views of the rows of :attr:`out`.
    """

    def __init__(self, traj: SineTrajectory, out: FloatArray | None = None) -> None:
        self.traj = traj
        n = traj.dof
        if out is not None and out.shape != (3, n):
            raise ParameterError("out", f"shape {out.shape}", f"shape (3, {n})")
        off = np.asarray(traj.offset_rad, dtype=np.float64)
        amp = np.asarray(traj.amplitude_rad, dtype=np.float64)
        w = np.asarray(traj.omega_rad_per_s, dtype=np.float64)
        self._w = w
        smooth = np.asarray(traj.smooth_start, dtype=bool)
        self._any_smooth = bool(smooth.any())
        # (joint, ω, offset) of the smooth-start joints, as Python floats for the scalar math
        self._smooth_joints = [(int(i), float(w[i]), float(off[i])) for i in np.flatnonzero(smooth)]
        # sin(ωt + [0, π/2, π]) = [sin, cos, −sin]; scaled by [a, aω, aω²], plus [off, 0, 0].
        self._shift = (0.0, 0.5 * np.pi, np.pi)
        self._w3 = np.tile(w, (3, 1))
        self._shift3 = np.array([[v] for v in self._shift]) * np.ones((1, n))
        self._coef3 = np.vstack([amp, amp * w, amp * w * w])
        self._off3 = np.vstack([off, np.zeros(n), np.zeros(n)])
        self.out = np.zeros((3, n)) if out is None else out
        self.q = self.out[0]
        self.dq = self.out[1]
        self.ddq = self.out[2]
        self._ph = np.zeros((3, n))
        # Held joints (no amplitude, no frequency) always evaluate to (offset, 0, 0). If every
        # other joint has the smooth start (the paper's FR3 sweep moves one joint), evaluate
        # only those, with scalar math: the same operations as the vectorised path, without
        # its five numpy calls; the held joints keep the values written here.
        held = (amp == 0.0) & (w == 0.0) & ~((off == 0.0) & np.signbit(off))  # −0.0 + 0 is +0
        self._scalar_only = bool(np.all(held | smooth))
        self._scalar_joints = [
            (int(i), float(w[i]), float(c[0]), float(c[1]), float(c[2]), float(off[i]))
            for i, c in zip(np.flatnonzero(~held), self._coef3.T[~held], strict=True)
        ]
        self._evaluate_vectorised(0.0)

    def evaluate(self, t_s: float) -> None:
        """Fill :attr:`out` (θd, θ̇d, θ̈d) at time ``t_s`` [s]."""
        if not self._scalar_only:
            self._evaluate_vectorised(t_s)
            return
        out = self.out
        s0, s1, s2 = self._shift
        for i, w, a, aw, aw2, off in self._scalar_joints:
            wt = w * t_s
            g, dg, ddg = a * math.sin(wt + s0), aw * math.sin(wt + s1), aw2 * math.sin(wt + s2)
            self._smooth_start(out, i, w, off, t_s, g, dg, ddg)

    def _evaluate_vectorised(self, t_s: float) -> None:
        ph = self._ph
        np.multiply(self._w3, t_s, out=ph)
        ph += self._shift3
        np.sin(ph, out=ph)
        ph *= self._coef3
        np.add(ph, self._off3, out=self.out)
        out = self.out
        for i, w, off in self._smooth_joints:
            self._smooth_start(out, i, w, off, t_s, ph.item(0, i), ph.item(1, i), ph.item(2, i))

    @staticmethod
    def _smooth_start(
        out: FloatArray, i: int, w: float, off: float, t_s: float, g: float, dg: float, ddg: float
    ) -> None:
        """Column ``i`` of :attr:`out` for θd = off + g·s, g = a sin(ωt) (g, g', g'' given)."""
        # s = 1 − e^(−ωt)(1 + ωt);  f = g·s:  f' = g' s + g s',  f'' = g'' s + 2 g' s' + g s''
        wt = w * t_s
        ex = math.exp(-wt)
        sm = 1.0 - ex * (1.0 + wt)
        dsm = w * w * t_s * ex
        ddsm = w * w * ex * (1.0 - wt)
        out[0, i] = off + g * sm
        out[1, i] = dg * sm + g * dsm
        out[2, i] = ddg * sm + 2.0 * dg * dsm + g * ddsm


def paper_wmm_trajectory(t_f_s: float = 2.5) -> SineTrajectory:
    """Scenarios A/B: θ1 = θ2 = 8 sin(0.2πt/tf), θ3 = 1.2 sin(0.3πt/tf), the rest held.

    Joint order [θR, θL, θ1..θ7]; held values 0, 1.7, −2.35, 0, 2.35, 0.23 (Section 4).
    """
    w_wheel = 0.2 * math.pi / t_f_s
    w_arm = 0.3 * math.pi / t_f_s
    return SineTrajectory(
        name="paper-wmm",
        offset_rad=(0.0, 0.0, 0.0, 0.0, 1.7, -2.35, 0.0, 2.35, 0.23),
        amplitude_rad=(8.0, 8.0, 1.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        omega_rad_per_s=(w_wheel, w_wheel, w_arm, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        smooth_start=(False,) * 9,
    )


def paper_fr3_trajectory(period_s: float = 20.0) -> SineTrajectory:
    """Scenarios C/D: θ1 = 0.7 sin(ωt)(1 − e^(−ωt)(1 + ωt)), ω = 2π/20, the rest held.

    Held values θ2..θ7 = 0.38, 1.01, −2.3, −0.51, 2.45, 1.17 (Section 4).
    """
    w = 2.0 * math.pi / period_s
    return SineTrajectory(
        name="paper-fr3",
        offset_rad=(0.0, 0.38, 1.01, -2.3, -0.51, 2.45, 1.17),
        amplitude_rad=(0.7, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        omega_rad_per_s=(w, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        smooth_start=(True, False, False, False, False, False, False),
    )


def hold_trajectory(q_rad: Sequence[float]) -> SineTrajectory:
    """Hold a constant joint position."""
    n = len(q_rad)
    return SineTrajectory(
        name="hold",
        offset_rad=tuple(float(v) for v in q_rad),
        amplitude_rad=(0.0,) * n,
        omega_rad_per_s=(0.0,) * n,
        smooth_start=(False,) * n,
    )
