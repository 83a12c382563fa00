"""Preallocated per-step log of a closed-loop run (state, command, controller internals)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rabic_contract.robot import RobotState

FloatArray = NDArray[np.float64]

SCENE_DECIMATION = 10  # scene observations every 10 steps (10 ms)

# log field <- RobotState attribute, and log field <- controller attribute (RABIC-only last)
STATE_FIELDS = {
    "q": "q_rad",
    "dq": "dq_rad_per_s",
    "tau_applied": "tau_cmd_Nm",
    "tau_measured": "tau_measured_Nm",
    "tau_ext": "tau_ext_Nm",
}
# log field <- controller signal (Controller.signals(); θr is θd for a controller without one)
CONTROLLER_FIELDS = {"tau_cmd": "tau", "theta_d": "theta_d", "theta_r": "theta_r"}
RABIC_FIELDS = {"xi1": "xi1", "xi2": "xi2", "z": "z", "psi_hat": "psi_hat", "phi_hat": "phi_hat"}


def controller_buffers(ctrl: Any) -> dict[str, np.ndarray]:
    """The controller's buffers by log field: :data:`CONTROLLER_FIELDS`, ``ctrl_limited``
    (its limiter's per-joint flags) and the :data:`RABIC_FIELDS` the controller has."""
    sig = ctrl.signals()
    out = {name: sig[signal] for name, signal in CONTROLLER_FIELDS.items() if signal in sig}
    out.setdefault("theta_r", sig["theta_d"])
    # per joint, whether the controller's limiter changed the command (both controllers own
    # a TorqueLimiter; the Controller protocol does not declare it)
    out["ctrl_limited"] = ctrl.limiter.limited
    out.update({name: sig[signal] for name, signal in RABIC_FIELDS.items() if signal in sig})
    return out


def _owner(a: np.ndarray) -> np.ndarray | None:
    """The C-contiguous 2-D float array that holds ``a``'s memory (``a`` being a view of it)."""
    base = a if a.base is None else a.base  # numpy points a view's base at the memory owner
    ok = isinstance(base, np.ndarray) and base.ndim == 2 and base.dtype == a.dtype
    return base if ok and base.flags.c_contiguous and base.size <= 4096 else None


def _span(a: np.ndarray) -> int:
    """Bytes from ``a``'s first element to its last (non-negative strides)."""
    return sum((d - 1) * st for d, st in zip(a.shape, a.strides, strict=True))


class BufferLog:
    """Per-step copies of persistent buffers, one slice assignment per block of memory.

    Buffers that are views of one C-contiguous 2-D array (rows of a controller's or a
    backend's state array) are copied together: the row range of that array that covers
    them, into a ``(steps, rows, cols)`` store. :attr:`views` then holds, per name, a strided
    view of the store with the shape ``(steps, *buffer.shape)``. Any other buffer gets a
    store of its own. The buffers must stay the same arrays, overwritten in place each step.
    """

    def __init__(self, steps: int, buffers: dict[str, np.ndarray]) -> None:
        self.buffers = dict(buffers)
        blocks: dict[int, tuple[np.ndarray, list[str]]] = {}
        self.pairs: list[tuple[np.ndarray, np.ndarray]] = []  # (source, store): store[k] = source
        self.views: dict[str, np.ndarray] = {}
        for name, a in buffers.items():
            owner = _owner(a)
            if owner is None or min(a.strides, default=0) < 0:
                store = np.zeros((steps, *a.shape), dtype=a.dtype)
                self.pairs.append((a, store))
                self.views[name] = store
            else:
                blocks.setdefault(id(owner), (owner, []))[1].append(name)
        for owner, names in blocks.values():
            row = owner.strides[0]  # [bytes]
            first = {n: buffers[n].ctypes.data - owner.ctypes.data for n in names}  # [bytes]
            last = {n: first[n] + _span(buffers[n]) for n in names}
            r0, r1 = min(first.values()) // row, max(last.values()) // row + 1
            src = owner[r0:r1]  # the rows that hold the buffers
            store = np.zeros((steps, *src.shape), dtype=src.dtype)
            self.pairs.append((src, store))
            for n in names:
                a = buffers[n]
                shape, strides = (steps, *a.shape), (store.strides[0], *a.strides)
                self.views[n] = np.ndarray(shape, a.dtype, store, first[n] - r0 * row, strides)

    def record(self, k: int) -> None:
        """Copy every buffer into row ``k``."""
        for src, store in self.pairs:
            store[k] = src

    def still_bound(self, buffers: dict[str, np.ndarray]) -> bool:
        """Whether ``buffers`` are still the arrays this log copies."""
        return buffers.keys() == self.buffers.keys() and all(
            buffers[n] is self.buffers[n] for n in self.buffers
        )


@dataclass
class RunLog:
    """Arrays of shape (steps, dof) unless stated; row k = tick k (state k, command k).

    :meth:`attach` makes the fields views of :class:`BufferLog` stores so that a tick costs a
    few slice assignments; :meth:`record_state` and :meth:`record_controller` work either way.
    """

    steps: int
    dof: int
    n_terms: int
    t_s: FloatArray = field(init=False)
    q: FloatArray = field(init=False)
    dq: FloatArray = field(init=False)
    tau_cmd: FloatArray = field(init=False)  # controller output sent at tick k
    ctrl_limited: NDArray[np.bool_] = field(init=False)  # the controller's limiter clipped tau_cmd[k]
    tau_applied: FloatArray = field(init=False)  # what the robot applied at tick k (state k)
    tau_measured: FloatArray = field(init=False)
    tau_ext: FloatArray = field(init=False)
    theta_d: FloatArray = field(init=False)
    theta_r: FloatArray = field(init=False)
    xi1: FloatArray = field(init=False)
    xi2: FloatArray = field(init=False)
    z: FloatArray = field(init=False)
    psi_hat: FloatArray = field(init=False)
    phi_hat: FloatArray = field(init=False)  # (steps, dof, n_terms)
    contact_force: FloatArray = field(init=False)  # (steps,)
    torque_limited: NDArray[np.bool_] = field(init=False)  # (steps,)
    scene: list[dict[str, Any]] = field(default_factory=list)
    n: int = 0
    _state_log: BufferLog | None = field(default=None, init=False, repr=False)
    _state_obj: RobotState | None = field(default=None, init=False, repr=False)
    _ctrl_log: BufferLog | None = field(default=None, init=False, repr=False)
    _ctrl_obj: Any = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        s, d = self.steps, self.dof
        self.t_s = np.zeros(s)
        for name in (
            "q",
            "dq",
            "tau_cmd",
            "tau_applied",
            "tau_measured",
            "tau_ext",
            "theta_d",
            "theta_r",
            "xi1",
            "xi2",
            "z",
            "psi_hat",
        ):
            setattr(self, name, np.zeros((s, d)))
        self.phi_hat = np.zeros((s, d, self.n_terms))
        self.contact_force = np.zeros(s)
        self.torque_limited = np.zeros(s, dtype=bool)  # the robot's own flag
        self.ctrl_limited = np.zeros((s, d), dtype=bool)

    def attach(self, state: RobotState, ctrl: Any) -> None:
        """Log ``state``'s and ``ctrl``'s buffers by blocks from now on (before recording).

        Both must keep overwriting the same arrays each tick, as the emulators and the
        controllers here do; :meth:`check_attached` tells whether they did.
        """
        self._state_log = BufferLog(self.steps, {n: getattr(state, a) for n, a in STATE_FIELDS.items()})
        self._state_obj = state
        self._ctrl_log = BufferLog(self.steps, controller_buffers(ctrl))
        self._ctrl_obj = ctrl
        for log in (self._state_log, self._ctrl_log):
            for name, view in log.views.items():
                setattr(self, name, view)

    def check_attached(self) -> None:
        """Raise if an attached controller replaced one of its buffers (its log would be stale)."""
        if self._ctrl_log is not None and not self._ctrl_log.still_bound(controller_buffers(self._ctrl_obj)):
            raise RuntimeError("the controller replaced a logged buffer during the run")

    def record_state(self, k: int, state: RobotState) -> None:
        """Row k of the robot side."""
        self.t_s[k] = state.time_s
        self.contact_force[k] = state.contact_force_N
        self.torque_limited[k] = state.torque_limited
        if state is self._state_obj and self._state_log is not None:
            for src, store in self._state_log.pairs:
                store[k] = src
            return
        self.q[k] = state.q_rad
        self.dq[k] = state.dq_rad_per_s
        self.tau_applied[k] = state.tau_cmd_Nm
        self.tau_measured[k] = state.tau_measured_Nm
        self.tau_ext[k] = state.tau_ext_Nm

    def record_controller(self, k: int, ctrl: Any) -> None:
        """Row k of the controller side (RABIC internals when present)."""
        if ctrl is self._ctrl_obj and self._ctrl_log is not None:
            for src, store in self._ctrl_log.pairs:
                store[k] = src
            return
        for name, buf in controller_buffers(ctrl).items():
            getattr(self, name)[k] = buf

    def trim(self, n: int) -> None:
        """Keep only the first n rows (a run that stopped early)."""
        self.n = n
        for name, value in list(vars(self).items()):
            if isinstance(value, np.ndarray) and value.shape[:1] == (self.steps,):
                setattr(self, name, value[:n])
        self.steps = n
