"""The Franka FR3 arm as MJCF, written from Franka's published data (see FR3_DATA.md).

Kinematics follow Craig's modified DH convention: the frame of link ``i`` is reached from
the frame of link ``i-1`` by ``Rx(alpha_i) Tx(a_i) Rz(theta_i) Tz(d_i)``. Since ``Rz`` and
``Tz`` commute, a link body sits at ``pos = (a, -d sin(alpha), d cos(alpha))`` with the
orientation ``Rx(alpha)`` in its parent, and its hinge is the body's z axis.

Collision geometry is a handful of primitive capsules per link (no meshes, no hand). Robot
geoms do not collide with each other (``contype``/``conaffinity`` bits), only with the
environment; see :data:`ROBOT_CONTYPE` and :data:`ENV_CONTYPE`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rabic_contract.errors import ParameterError
from rabic_contract.fr3 import JOINT_NAMES as JOINT_NAMES
from rabic_contract.fr3 import N_JOINTS as N_JOINTS
from rabic_contract.fr3 import (  # the joint interface, shared with the FR3 bridge: re-exported
    DQ_MAX_rad_per_s as DQ_MAX_rad_per_s,
)
from rabic_contract.fr3 import Q_MAX_rad as Q_MAX_rad
from rabic_contract.fr3 import Q_MIN_rad as Q_MIN_rad
from rabic_contract.fr3 import TAU_MAX_Nm as TAU_MAX_Nm
from rabic_contract.fr3 import TAU_RATE_MAX_Nm_per_s as TAU_RATE_MAX_Nm_per_s

FloatArray = NDArray[np.float64]

BODY_NAMES: tuple[str, ...] = tuple(f"fr3_link{i}" for i in range(8))
ACTUATOR_NAMES: tuple[str, ...] = tuple(f"fr3_motor{i}" for i in range(1, 8))
EE_SITE = "ee"

# Modified DH (a [m], d [m], alpha [rad]) for joints 1..7, then the flange.
DH_A_m: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088)
DH_D_m: tuple[float, ...] = (0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0)
DH_ALPHA_rad: tuple[float, ...] = (
    0.0,
    -math.pi / 2,
    math.pi / 2,
    math.pi / 2,
    -math.pi / 2,
    math.pi / 2,
    math.pi / 2,
)
FLANGE_D_m = 0.107

# Identified joint parameters (torque control, published values).
ARMATURE_kgm2: tuple[float, ...] = (0.195, 0.195, 0.195, 0.195, 0.074, 0.074, 0.074)
DAMPING_Nms_per_rad = 0.21
FRICTIONLOSS_Nm: tuple[float, ...] = (1.137, 1.137, 1.137, 1.137, 0.763, 0.44, 0.248)

# Link inertials in the link frames: mass [kg], com [m], (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) [kg m^2].
LINK_MASS_kg: tuple[float, ...] = (
    2.3966,
    2.9275,
    2.9355,
    2.2449,
    2.6156,
    2.3271,
    1.8170,
    0.6271,
)
LINK_COM_m: tuple[tuple[float, float, float], ...] = (
    (-0.0172, 0.0004, 0.0745),
    (0.0, -0.01813, -0.03860),
    (0.00318, -0.07432, 0.00881),
    (0.04070, -0.00482, -0.02897),
    (-0.04591, 0.06305, -0.00852),
    (-0.00160, 0.02925, -0.09730),
    (0.05971, -0.04103, -0.01017),
    (0.00452, 0.00863, -0.01616),
)
LINK_INERTIA_kgm2: tuple[tuple[float, float, float, float, float, float], ...] = (
    (0.0090, 0.0115, 0.0085, 0.0, 0.0020, 0.0),
    (0.023927, 0.022482, 0.006350, 1.33e-5, -1.14e-4, -0.001995),
    (0.041939, 0.025145, 0.061702, 2.03e-4, 0.004078, -0.004225),
    (0.024101, 0.019741, 0.019044, 0.002405, -0.002856, -0.002104),
    (0.034530, 0.028882, 0.041255, 0.013226, 0.010151, -0.000976),
    (0.051610, 0.047877, 0.016424, -0.005715, -0.003567, 0.010674),
    (0.005412, 0.014058, 0.016081, 0.006193, 0.001422, -0.001314),
    (2.11e-4, 1.77e-4, 5.99e-5, -2.43e-5, 4.56e-5, 8.74e-5),
)

# Collision capsules per link, in the link frame: (from xyz, to xyz, radius) [m].
# Rough FR3 envelopes: the shoulder/elbow/wrist housings lie along each joint axis (the
# link's z), the upper arm along link 3's z, the forearm along link 5's z.
_Capsule = tuple[tuple[float, float, float], tuple[float, float, float], float]
LINK_CAPSULES_m: tuple[tuple[_Capsule, ...], ...] = (
    (((0.0, 0.0, 0.05), (0.0, 0.0, 0.15), 0.075), ((-0.11, 0.0, 0.06), (-0.02, 0.0, 0.06), 0.06)),
    (((0.0, 0.0, -0.19), (0.0, 0.0, -0.06), 0.06),),
    (((0.0, 0.0, -0.06), (0.0, 0.0, 0.06), 0.06), ((0.0, 0.0, 0.0), (0.0, -0.14, 0.0), 0.06)),
    (((0.0, 0.0, -0.18), (0.0, 0.0, -0.06), 0.06), ((0.0, 0.0, -0.03), (0.06, 0.0, -0.03), 0.055)),
    (
        ((0.0, 0.0, -0.06), (0.0, 0.0, 0.06), 0.06),
        ((-0.02, 0.05, 0.0), (-0.0825, 0.12, 0.0), 0.055),
    ),
    (((0.0, 0.0, -0.31), (0.0, 0.0, -0.20), 0.06), ((0.0, 0.07, -0.19), (0.0, 0.07, -0.05), 0.03)),
    (((0.0, 0.0, -0.05), (0.0, 0.0, 0.03), 0.055), ((0.02, 0.0, 0.0), (0.088, 0.0, 0.0), 0.05)),
    (((0.0, 0.0, -0.02), (0.0, 0.0, 0.065), 0.045),),
)

# Collision bits: robot geoms collide with the environment, never with each other.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
ENV_CONTYPE, ENV_CONAFFINITY = 1, 3

OPTIONS_XML = (
    '<option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10" '
    'gravity="0 0 -9.81" jacobian="dense"/>'
)

NOMINAL_Q_rad: tuple[float, ...] = (0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398)


@dataclass(frozen=True, slots=True)
class MjcfFragment:
    """Pieces of MJCF to paste into a model.

    Attributes:
        body: the ``<body>`` tree (goes inside ``<worldbody>`` or another body).
        actuators: ``<motor>`` elements (go inside ``<actuator>``).
        defaults: ``<default>`` classes the body uses (go inside the top ``<default>``).
    """

    body: str
    actuators: str
    defaults: str


def _f(values: tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{v:.10g}" for v in values)


def dh_link_pose(i: int) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """Placement of link ``i`` (1..7) in link ``i-1`` at zero joint angle.

    Args:
        i: link index, 1..7.

    Returns:
        ``(pos [m], quat (w, x, y, z))`` of the body in its parent.
    """
    if not 1 <= i <= N_JOINTS:
        raise ParameterError("i", f"got {i}", "1..7")
    a, d, alpha = DH_A_m[i - 1], DH_D_m[i - 1], DH_ALPHA_rad[i - 1]
    pos = (a, -d * math.sin(alpha), d * math.cos(alpha))
    quat = (math.cos(alpha / 2), math.sin(alpha / 2), 0.0, 0.0)
    return pos, quat


def _link_geoms(i: int) -> str:
    lines = []
    for k, (p0, p1, r) in enumerate(LINK_CAPSULES_m[i]):
        lines.append(
            f'<geom name="fr3_link{i}_c{k}" class="fr3_collision" type="capsule" '
            f'fromto="{_f(p0 + p1)}" size="{r:.4g}"/>'
        )
    return "".join(lines)


def _inertial(i: int) -> str:
    return (
        f'<inertial pos="{_f(LINK_COM_m[i])}" mass="{LINK_MASS_kg[i]:.10g}" '
        f'fullinertia="{_f(LINK_INERTIA_kgm2[i])}"/>'
    )


def arm_fragment(pos_m: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> MjcfFragment:
    """The FR3 arm (link0 ... link7, flange site ``ee``) as an attachable MJCF fragment.

    Args:
        pos_m: position of ``fr3_link0`` in its parent body [m].
        yaw_rad: rotation of ``fr3_link0`` about the parent's z axis [rad].

    Returns:
        The body tree, the torque actuators (motor, gear 1, unlimited ctrl: the emulator
        enforces limits in Python) and the default classes the tree uses.
    """
    if len(pos_m) != 3 or not all(math.isfinite(v) for v in pos_m):
        raise ParameterError("pos_m", f"got {pos_m!r}", "three finite floats [m]")
    if not math.isfinite(yaw_rad):
        raise ParameterError("yaw_rad", f"got {yaw_rad!r}", "a finite angle [rad]")
    quat0 = (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))
    parts = [
        f'<body name="fr3_link0" pos="{_f(pos_m)}" quat="{_f(quat0)}">',
        _inertial(0),
        _link_geoms(0),
    ]
    for i in range(1, N_JOINTS + 1):
        pos, quat = dh_link_pose(i)
        j = i - 1
        parts.append(f'<body name="fr3_link{i}" pos="{_f(pos)}" quat="{_f(quat)}">')
        parts.append(_inertial(i))
        parts.append(
            f'<joint name="fr3_joint{i}" type="hinge" axis="0 0 1" limited="true" '
            f'range="{Q_MIN_rad[j]:.10g} {Q_MAX_rad[j]:.10g}" armature="{ARMATURE_kgm2[j]:.10g}" '
            f'damping="{DAMPING_Nms_per_rad:.10g}" frictionloss="{FRICTIONLOSS_Nm[j]:.10g}"/>'
        )
        parts.append(_link_geoms(i))
    parts.append(f'<site name="{EE_SITE}" pos="0 0 {FLANGE_D_m:.10g}" size="0.01" rgba="1 0 0 1"/>')
    parts.append("</body>" * (N_JOINTS + 1))
    actuators = "".join(
        f'<motor name="{ACTUATOR_NAMES[i]}" joint="{JOINT_NAMES[i]}" gear="1" ctrllimited="false"/>'
        for i in range(N_JOINTS)
    )
    defaults = (
        '<default class="fr3_collision">'
        f'<geom contype="{ROBOT_CONTYPE}" conaffinity="{ROBOT_CONAFFINITY}" condim="3" '
        'friction="0.5 0.005 0.0001" rgba="0.92 0.92 0.95 1" group="0"/>'
        "</default>"
    )
    return MjcfFragment(body="".join(parts), actuators=actuators, defaults=defaults)


def fixed_base_model_xml(with_floor: bool = True) -> str:
    """A standalone fixed-base FR3 at the world origin.

    Args:
        with_floor: add a floor plane at z = 0 (named ``floor``).

    Returns:
        Complete MJCF text.
    """
    frag = arm_fragment()
    floor = (
        f'<geom name="floor" type="plane" size="3 3 0.1" contype="{ENV_CONTYPE}" '
        f'conaffinity="{ENV_CONAFFINITY}" rgba="0.8 0.8 0.8 1"/>'
        if with_floor
        else ""
    )
    return (
        '<mujoco model="fr3">'
        '<compiler angle="radian" autolimits="true"/>'
        f"{OPTIONS_XML}"
        f"<default>{frag.defaults}</default>"
        f"<worldbody>{floor}{frag.body}</worldbody>"
        f"<actuator>{frag.actuators}</actuator>"
        "</mujoco>"
    )
