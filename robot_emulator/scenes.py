"""Scene builders: complete MJCF text for the FR3 (Scenarios C/D) and the WMM (A/B) scenes.

All geometry lives in two frozen parameter classes, :class:`FR3SceneParams` and
:class:`WMMSceneParams`, so scenes can be tuned without touching the builders. Geom and body
names used by the emulators are module constants (``FLOOR_GEOM``, ``OBSTACLE_BODY`` ...).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rabic_contract.errors import ParameterError
from robot_emulator.fr3_model import (
    ENV_CONAFFINITY,
    ENV_CONTYPE,
    OPTIONS_XML,
    ROBOT_CONAFFINITY,
    ROBOT_CONTYPE,
    arm_fragment,
)

FLOOR_GEOM = "floor"
OBSTACLE_BODY = "obstacle"  # the free box the robot pushes (FR3: the 1.766 kg box; WMM: red)
SUPPORT_GEOM = "support"  # what the obstacle rests on (FR3: pedestal; WMM: yellow box)
BASE_BODY = "wmm_base"
BASE_JOINT = "wmm_base_free"
WHEEL_JOINTS = ("wheel_right", "wheel_left")
WHEEL_ACTUATORS = ("wheel_right_motor", "wheel_left_motor")
CASTER_KINDS = ("sphere", "fixed_wheel")  # WMMSceneParams.caster_kind

_Vec2 = tuple[float, float]
_Vec3 = tuple[float, float, float]


def _f(values: tuple[float, ...]) -> str:
    return " ".join(f"{v:.10g}" for v in values)


def _yaw_quat(yaw_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))


def _check_positive(name: str, values: tuple[float, ...]) -> None:
    if not all(math.isfinite(v) and v > 0 for v in values):
        raise ParameterError(name, f"got {values!r}", "finite values > 0")


def _check_finite(name: str, values: tuple[float, ...]) -> None:
    if not all(math.isfinite(v) for v in values):
        raise ParameterError(name, f"got {values!r}", "finite values")


def _box_inertia(mass_kg: float, size_m: _Vec3) -> _Vec3:
    x, y, z = size_m
    return (
        mass_kg * (y * y + z * z) / 12,
        mass_kg * (x * x + z * z) / 12,
        mass_kg * (x * x + y * y) / 12,
    )


def _floor_xml() -> str:
    return (
        f'<geom name="{FLOOR_GEOM}" type="plane" size="5 5 0.1" contype="{ENV_CONTYPE}" '
        f'conaffinity="{ENV_CONAFFINITY}" friction="1 0.005 0.0001" rgba="0.75 0.75 0.75 1"/>'
    )


def _header(name: str, defaults: str) -> str:
    return (
        f'<mujoco model="{name}"><compiler angle="radian" autolimits="true"/>{OPTIONS_XML}'
        '<visual><global offwidth="1280" offheight="720"/></visual>'
        f"<default>{defaults}"
        f'<default class="env"><geom contype="{ENV_CONTYPE}" conaffinity="{ENV_CONAFFINITY}" '
        'condim="3"/></default></default>'
        '<worldbody><light pos="0 0 3" dir="0 0 -1" directional="true"/>'
    )


# --------------------------------------------------------------------------------------
# FR3, Scenarios C/D
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FR3SceneParams:
    """Geometry of the fixed-base FR3 scene with the Scenario C/D obstacle.

    The arm stands at the origin on the floor. The obstacle is a free box of the paper's
    1.766 kg resting on a fixed pedestal, placed in the sweep of the wrist while joint 1
    moves negative along the Scenario C/D trajectory
    ``θd1(t) = 0.7 sin(ωt)(1 − exp(−ωt)(1 + ωt))``, ``θd2..7 = 0.38, 1.01, −2.3, −0.51, 2.45,
    1.17``. At that pose the wrist (link 6 housing, link 7) is 0.44–0.52 m from the joint-1
    axis at heights 0.25–0.42 m, the flange pointing down, and moves tangentially. The box
    centre sits at radius 0.48 m, azimuth 0.125 rad, its x axis radial (yaw = azimuth), so
    the wrist pushes square onto its +y face. The first contact, the link-6 housing on the
    box face's inner edge near (0.38, 0.20, 0.36) m, comes at θ1 ≈ −0.30 rad (t ≈ 11.6 s
    under RABIC, 11.8 s under PD, which lags), 0.36 rad before the sweep's extreme
    (θd1 = −0.664 rad at t = 15 s). Nothing touches the box during the positive sweep.

    Why 0.36 rad: the box must be pushable by PD and not by RABIC. A push on the wrist is a
    moment about joint 1 *and* about joint 3 (nearly coaxial with it: θd2 = 0.38 tilts it by
    22°), so both joints' stiffnesses act in series: PD's kp = 31.2 and 9.6 give ~7 Nm/rad,
    and PD reaches the box's sliding torque only once θd1 has run ~0.3 rad past the contact
    (the first scene's contact at −0.40 rad left 0.26 rad: PD peaked at 3.0 Nm and moved the
    box 4.7 mm). RABIC's references yield with Kr = 10 and 1 on joints 1 and 3 in series
    (~0.9 Nm/rad) plus the damping Br θ̇d1: its push stays near 2 Nm whatever the overrun.
    The contact is then 1.3 s before PD breaks the box loose (t ≈ 13 s, the paper's PD
    peak at 13.2 s).

    Friction arithmetic (default ``box_friction`` 0.6, which wins all the box's contacts
    through its geom priority): sliding needs ``μ m g = 0.6 · 1.766 · 9.81 ≈ 10.4 N``; the
    contact is 0.44 m from the joint-1 axis, so joint 1 needs about
    ``10.4 N · 0.44 m ≈ 4.5 Nm`` to keep the box sliding — just under the paper's PD peak of
    −5.0 Nm. The push acts ~0.16 m above the box bottom, so ``μ h ≈ 0.10 m`` stays below
    the box's half-width along the push (0.15 m): the box slides rather than topples.

    Attributes:
        no_obstacle: leave out the box and the pedestal (free-space runs).
        box_size_m: full box size along its own (radial, tangential, vertical) axes [m].
        box_mass_kg: box mass [kg].
        box_friction: sliding friction coefficient of the box (all its contacts).
        box_xy_m: box centre in the world (= the arm's link0 frame) [m].
        box_yaw_rad: box yaw about world z [rad].
        pedestal_height_m: top of the fixed pedestal [m]; 0 puts the box on the floor.
        pedestal_size_xy_m: pedestal footprint [m], centred under the box.
        box_solref: MuJoCo ``solref`` (time constant [s], damping ratio) of the box's
            contacts (it has geom priority, so it sets the robot–box contact). 0.1 s: a
            padded box, like the real obstacle and the robot's covers. The first touch
            accelerates the free 1.766 kg box to the wrist's ~7 cm/s within about one time
            constant; its reaction is an impact spike on joint 1, the same under either
            controller, ≈ 3.5 Nm at 0.1 s, 5.4 Nm at 0.05 s and 7.0 Nm at MuJoCo's stiff
            default 0.02 s. Only at 0.1 s is PD's sustained push (≈ 3.7 Nm) larger than the
            spike, as in the paper (its PD and RABIC peaks come 1.6 and 4.1 s after the
            contact).
    """

    no_obstacle: bool = False
    box_size_m: _Vec3 = (0.24, 0.30, 0.20)
    box_mass_kg: float = 1.766
    box_friction: float = 0.6
    box_xy_m: _Vec2 = (0.4763, 0.0598)  # radius 0.48 m, azimuth 0.125 rad
    box_yaw_rad: float = 0.125
    pedestal_height_m: float = 0.20
    pedestal_size_xy_m: _Vec2 = (0.50, 0.50)
    box_solref: _Vec2 = (0.1, 1.0)

    def __post_init__(self) -> None:
        _check_positive("box_size_m", self.box_size_m)
        _check_positive("box_mass_kg", (self.box_mass_kg,))
        _check_positive("pedestal_size_xy_m", self.pedestal_size_xy_m)
        _check_finite("box_xy_m", self.box_xy_m)
        _check_finite("box_yaw_rad", (self.box_yaw_rad,))
        _check_positive("box_solref", self.box_solref)
        if not (math.isfinite(self.box_friction) and 0.0 <= self.box_friction <= 5.0):
            raise ParameterError("box_friction", f"got {self.box_friction!r}", "0 <= μ <= 5")
        if not (math.isfinite(self.pedestal_height_m) and 0.0 <= self.pedestal_height_m < 1.5):
            raise ParameterError("pedestal_height_m", f"got {self.pedestal_height_m!r}", "0 <= h < 1.5 [m]")
        if math.hypot(*self.box_xy_m) < 0.15:
            raise ParameterError("box_xy_m", f"got {self.box_xy_m!r}", "at least 0.15 m from the arm")

    @property
    def box_center_m(self) -> _Vec3:
        """Initial box centre, resting on the pedestal (or floor) [m]."""
        return (*self.box_xy_m, self.pedestal_height_m + self.box_size_m[2] / 2)


def fr3_scene_xml(params: FR3SceneParams | None = None, *, no_obstacle: bool | None = None) -> str:
    """Complete MJCF of the fixed-base FR3 scene.

    Args:
        params: scene geometry; defaults to :class:`FR3SceneParams()`.
        no_obstacle: if given, overrides ``params.no_obstacle``.

    Returns:
        MJCF text with a floor named ``floor``, the arm, and (unless ``no_obstacle``) a free
        box body ``obstacle`` on a fixed pedestal geom ``support``.
    """
    p = params if params is not None else FR3SceneParams()
    skip = p.no_obstacle if no_obstacle is None else no_obstacle
    arm = arm_fragment((0.0, 0.0, 0.0), 0.0)
    parts = [_header("fr3_scene", arm.defaults), _floor_xml(), arm.body]
    if not skip:
        bx, by, bz = p.box_center_m
        q = _f(_yaw_quat(p.box_yaw_rad))
        half = _f(tuple(s / 2 for s in p.box_size_m))
        if p.pedestal_height_m > 0:
            ph = p.pedestal_height_m / 2
            parts.append(
                f'<geom name="{SUPPORT_GEOM}" class="env" type="box" pos="{bx:.10g} {by:.10g} '
                f'{ph:.10g}" quat="{q}" size="{_f(tuple(s / 2 for s in p.pedestal_size_xy_m))} '
                f'{ph:.10g}" rgba="0.45 0.35 0.25 1"/>'
            )
        parts.append(
            f'<body name="{OBSTACLE_BODY}" pos="{bx:.10g} {by:.10g} {bz:.10g}" quat="{q}">'
            f'<freejoint name="{OBSTACLE_BODY}_free"/>'
            f'<inertial pos="0 0 0" mass="{p.box_mass_kg:.10g}" '
            f'diaginertia="{_f(_box_inertia(p.box_mass_kg, p.box_size_m))}"/>'
            f'<geom name="{OBSTACLE_BODY}_geom" class="env" type="box" size="{half}" '
            f'friction="{p.box_friction:.10g} 0.005 0.0001" priority="1" '
            f'solref="{_f(p.box_solref)}" rgba="0.85 0.2 0.2 1"/></body>'
        )
    parts.append(f"</worldbody><actuator>{arm.actuators}</actuator></mujoco>")
    return "".join(parts)


# --------------------------------------------------------------------------------------
# WMM, Scenarios A/B
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class WMMSceneParams:
    """Geometry of the wheeled mobile manipulator and its table scene (Scenarios A/B).

    The base is a box with a free joint; its body frame sits at wheel-axle height midway
    between the wheels, x = heading, so the differential-drive yaw axis passes through the
    body origin (and through FR3 link0, which stands on the base top above it: base yaw and
    joint 1 turn about the same vertical axis). Both wheel hinges turn about the base's +y
    axis: equal positive wheel angles roll the base forward along +x. The right wheel is at
    y = −half_track.

    **Which collision the scene stages, and why.** The paper's trajectory drives the base
    straight (θd,1 = θd,2 = 8 sin(0.2πt/tf): 0.8 m forward by 6.25 s at r = 0.1 m, ~0.19 m/s
    around the impact) while arm joint 1 sweeps (θd,3 = 1.2 sin(0.3πt/tf), 0 → 1.2 rad by
    4.17 s, |θ̇d,3| ≤ 0.45 rad/s); the other joints are fixed. Two collisions fit that
    trajectory: the base carrying the arm into a box ahead, or the sweep striking a box
    beside the base's path. Section 4 (Scenario B) says the contact force "rapidly
    decrease[s] and eventually approach[es] zero" as θr deviates from θd, and that is only
    possible when the joint whose reference must yield has a long lever to the contact.
    With the paper's impedance (Mr = 1, Br = 20, Kr = 1 on every joint) a contact torque τ
    makes a joint's reference yield at about τ / Br. A wheel feels r/2 = 0.05 m of lever per
    newton of push along the heading: it yields at F/400 rad/s, against θ̇d ≈ 1.8 rad/s, so
    a base driven into a box keeps pushing with all its traction (measured on the first
    scene, where link 7 struck the box's face towards the oncoming base: B.3's force rose
    from 131 to 196–270 N, 0.5–1.5 s after the impact). Joint 1 feels the contact at
    ~0.4 m: it yields at 0.4 F / 20 rad/s, and cancels the sweep's 0.4 rad/s at F ≈ 20 N.
    The scene therefore puts the box **beside the base's path, struck by the sweep on a
    face parallel to the heading**: the base's motion runs along the face, and only the
    sweep presses into it. Then under PD the contact holds while θd,3 runs ahead of the
    stalled arm (until ~7 s), and under RABIC joint 1's reference yields and, because
    yielding rotates the flange back along its sweep, away from the face, the force falls
    to the damping-following force Br θ̇d,3 / lever (≈ 15 N) and to zero when θ̇d,3 does
    (4.17 s).

    The arm is mounted so that the paper's pose reaches **forward**: link0 yawed by −π/2
    puts the flange at θ1 = 0 straight ahead of the base (7.4° to the left, 0.5 m from the
    axis, z ≈ 0.73 m, pointing down), and the positive sweep carries it out to the base's
    left (76° at θ1 = 1.2). Its world velocity is then mostly sideways: the sweep's backward
    component (−0.5 θ̇1 sin α) nearly cancels the base's forward 0.19 m/s (t = 1–2.5 s: the
    flange moves +y at 0.16 → 0.06 m/s, +x at 0.04–0.07 m/s). With the previous mount (yaw π,
    flange on the base's right) every point the sweep reaches also moves forward with the
    base, so any box it strikes is also pushed by the base.

    The red box stands on the yellow box, on a table to the left of the base's path: its
    inner (−y) face at y = 0.36 m, 0.11 m outside the base's flank (the table's near edge at
    0.30 m, its top at 0.45 m, above the base top, as before). Link 7 and the link-6 housing
    (z 0.73–0.90 m) meet that face at t ≈ 1.23 s (θ1 ≈ 0.52 rad, flange azimuth ≈ 37°). The
    box is 0.30 m tall (top at 0.92 m, above the wrist): the wrist strikes a vertical face,
    not an edge. An edge contact (the first scene's box top just under link 6) lets the
    capsules ride onto the top, turns the contact normal downwards and wedges the arm
    between the box and the base's drive (link 6 pressed down with 100–200 N). The box is
    0.60 m long along the path: as the base advances (0.57 m after the impact) the PD arm,
    stalled against the face, slides along it and stays in contact. It is 0.36 m wide along
    the push: with the wrist pushing ~0.18 m above its bottom, ``μ h = 0.9 · 0.18 = 0.16 <
    w/2 = 0.18``, so a box pushed on a flat support slides rather than tips (measured: tilt
    < 0.5° while it slides 0.17 m); only the yellow box's edge tips it (below).

    **Which boxes move** is set by the robot, not by the box: the FR3 sweeping joint 1 (and
    joint 3, on the same axis while joint 2 is 0) at 87 Nm pushes ~87 / 0.5 ≥ 170 N at the
    flange, and its reaction is a yaw moment on the base that the drive wheels hold with at
    most ``2 τ_wheel b / r = 2 · 8 · 0.25 / 0.1 = 40 Nm`` (the casters swivel, see
    ``caster_kind``). The light boxes (22 / 44 N of friction) are carried by the sweep for
    its whole reach: their centre moves 0.166 m across the path (0.54 → 0.706 m, and 0.06 m
    along it), measured the same for 2–6 kg and contact time constants 0.02–0.1 s on a
    yellow box too large to fall from. The 20 kg box (177 N) needs PD's full push, the base
    yields in yaw (0.33–0.45 rad) and the box moves only 0.07–0.13 m across (16–24 kg): the
    paper's "pushed; however, the robot lacks sufficient actuation power to sustain the
    motion".

    **Which boxes fall** is decided by that difference of travel, as in the paper ("PD
    control pushes the box until it falls, while the 20 kg box moves without knocking
    over"): the red box stands at the yellow box's far edge (``yellow_box_size_m``), its
    centre 0.17 m inside it, its far face 1 cm beyond it. Once part of the box overhangs, it
    pivots on that edge, and a push F at height h tips it when F h > m g d (d: centre to
    edge); at the sliding force μ m g that holds for d < μ h ≈ 0.16–0.19 m (the wrist meets
    the face 0.16–0.22 m above the box's bottom), so every pushed box starts to tilt on the
    edge. Whether it goes over is whether the push keeps coming: the sweep carries a light
    box on to the end of its reach and turns it over the edge (it falls onto the table: tilt
    > 90°, every 2–6 kg box at 0.02, 0.05 and 0.1 s); PD's push on a heavy box stalls when
    the base yields in yaw and leaves it leaning on the edge (16–24 kg: tilt ≤ 11°, pushed
    0.07–0.12 m). What separates them is whether PD's push (~200 N sustained, limited by the
    base's yaw) beats the box's friction with force to spare; the threshold lies between 10
    and 13 kg (12 kg falls on the padded contact only). It holds only within a window of the
    edge's position, measured over the same masses and time constants: the edge at
    0.70–0.715 m works; at 0.695 m the 16 kg box on the stiff contact goes over too (tilt
    49°; at 0.69 m also at 0.05 s), at 0.72 m the 2–3 kg boxes on the stiff contact stay
    (tilt 13° and 38°): 0.71 m sits 1–1.5 cm inside the first limit, 0.5–1 cm inside the
    second. RABIC does not carry any box (B.1/B.2 move it
    0.1–5 cm, tilt < 0.5°; B.3 < 1 mm), so the edge changes no B run (every B metric within
    a few newtons of the scene without it).

    Contact properties: the red box's contacts take its own ``red_box_solref`` (priority),
    MuJoCo's stiff default 0.02 s by default ("collisions with a stiff object", Section 4);
    0.05 and 0.1 s (a padded box) are checked as variations. The paper's friction 0.9 is the
    red box on the yellow box (an explicit contact pair); the robot's links meet the box
    with ``robot_box_friction`` 0.5, the FR3 model's own link friction (MuJoCo would take the
    larger of the two geoms' values). With 0.9 there too, the base's forward motion drags
    the stalled arm along the face with 0.9 N of friction per newton of push; that force
    passes near the joint-1 axis (the friction's moment cancels two thirds of the normal
    force's), joint 1 barely feels it and RABIC's force after the impact stays ~3× higher
    (measured: 40–47 N for 1.5 s).

    Attributes:
        no_obstacle: leave out the table and both boxes.
        base_size_m: base box (x, y, z) [m].
        base_mass_kg: base mass [kg] (wheels and arm come on top).
        base_top_z_m: height of the base's top face, where FR3 link0 stands [m].
        base_xy_m: initial base position [m]; heading +x.
        wheel_radius_m: driven wheel radius r [m].
        wheel_width_m: wheel width [m].
        wheel_mass_kg: mass of each wheel [kg].
        half_track_m: wheel y offset b (wheels at y = ±b) [m].
        wheel_friction: wheel–floor sliding friction.
        wheel_spring_N_per_m: stiffness of each drive wheel's suspension, a passive slide
            joint ``wheel_<side>_suspension`` (z, up = compression) between the base and the
            wheel; 0 mounts the wheels rigidly. A real base keeps its drive wheels on the
            floor with a sprung suspension; without one the push on the arm rocks the base on
            its rear casters, the wheels bounce off the floor (at times every contact is
            open) and spin with a fraction of their torque, and neither PD nor RABIC results
            mean much.
        wheel_preload_N: suspension force at zero deflection [N] (each wheel): ~70 % of
            the ~1000 N robot weight on the two drive wheels.
        wheel_travel_m: suspension travel (±) [m].
        wheel_spring_damping_Ns_per_m: suspension damping [N s/m].
        wheel_armature_kg_m2: reflected rotor inertia of each geared wheel drive [kg m^2]
            (e.g. a 1e-4 kg m^2 rotor through a 30:1 gear). Without it a slipping wheel has
            only its own 0.01 kg m^2, and the paper's wheel kd = 24 is unstable at 1 ms
            (kd Δt / I > 2, RABIC_NOTES.md): the wheel chatters between its torque limits.
        caster_kind: what stands at the caster positions (validated, one of
            ``CASTER_KINDS``). ``"sphere"`` (default): frictionless spheres (condim 1),
            ideal swivel casters as on most differential-drive bases: the base's yaw is then
            held by its drive wheels alone (at most ``2 τ_wheel b / r`` = 40 Nm), and a
            RABIC base whose wheel references split under the contact's yaw moment
            (``τR,L = (r/2) F ± (r/2b) Mz``) simply turns a little (0.02 rad in B.3).
            ``"fixed_wheel"``: passive fixed-direction wheels, cylinders on unactuated hinges
            ``wmm_caster_<corner>_roll`` about the base's +y axis, that roll forward but
            resist lateral slip with friction ``caster_friction``, so yawing the base needs
            their lateral scrub (the first scene's choice, against a base-driven push that
            yawed the base off the box). With them the base cannot follow the wheel
            references' split: the two wheel controllers push against each other at their
            ±8 Nm limits for seconds after every contact (measured in B.1–B.3: 2400–3700
            steps per wheel) and PD's A.3 push stops being limited by the base, which pins
            the box harder (last-1-s force 44 % instead of 90 % of the first second's, the
            box pushed 0.16 instead of 0.12 m). The rolling hinges are passive: they are not
            among the 9 commanded joints, and their floor contacts (like the drive wheels')
            do not enter ``tau_ext``.
        caster_radius_m: caster sphere / passive wheel radius [m].
        caster_width_m: passive wheel width [m] (``"fixed_wheel"`` only).
        caster_mass_kg: passive wheel mass [kg] (``"fixed_wheel"`` only).
        caster_friction: passive wheel–floor sliding friction (``"fixed_wheel"`` only;
            resists lateral slip).
        caster_x_m: caster x offsets (±) [m]: 0.35 m, near the ends of the 0.8 m base, so
            a push on the arm (up to ~300 N at ~0.8 m height) cannot tip the base onto two
            casters and unload the drive wheels (by ``F h / caster_x_m``).
        caster_y_m: caster y offsets (±) [m]: four casters at the base corners
            ``(±caster_x_m, ±caster_y_m)``; 0 gives the two centre-line casters
            ``(±caster_x_m, 0)``. Two casters and two wheels make a diamond support whose
            tipping lines pass only ~0.18 m from the centre: the push on the arm (~0.75 m
            high, 0.45 m to the side) lifts the loaded wheel and a caster, the unloaded wheel
            spins and the base yaws away. Four corner casters (as on common two-wheel
            differential-drive platforms) make the support the base rectangle.
        arm_yaw_rad: yaw of FR3 link0 on the base [rad]: −π/2 makes the paper's pose reach
            forward at θ1 = 0 and sweep out to the left (see above).
        table_xy_m: table centre [m].
        table_size_m: table (x, y) footprint and top thickness [m]. The top is 0.02 m thick,
            its underside at 0.43 m, 3 cm above the base's top: the table's near edge is only
            5 cm outside the base's flank, and when PD's push on the 20 kg box yaws the base
            (0.45 rad) its front corner passes under the table top. With a 0.04 m top (1 cm
            of clearance) the corner struck it (408 N at 5.0 s in A.3, the base rising on its
            suspension), a robot–table contact that is not the paper's collision and that
            counted in A.3's force (its last second 293 instead of 171 N).
        table_top_z_m: height of the table top [m].
        yellow_box_xy_m: yellow box centre (x, y) [m]; it stands on the table top.
        yellow_box_size_m: yellow box full size [m]: 0.35 m across the path puts its far
            edge at y = 0.71 m, 0.17 m beyond the red box's centre, where the sweep's reach
            tips the light boxes over it and PD's stalled push does not tip the 20 kg box
            (see "Which boxes fall"); its inner face stays flush with the red box's.
        yellow_box_mass_kg: yellow box mass [kg] (welded to the world).
        red_box_xy_m: red box centre (x, y) [m]; it rests on the yellow box.
        red_box_size_m: red box full size [m].
        red_box_mass_kg: red box mass [kg] (paper: 2.5, 5 or 20).
        red_box_friction: friction of the red box on the yellow box (the paper's 0.9),
            through an explicit contact pair.
        robot_box_friction: friction of the robot's links on the red box (0.5, the FR3
            model's link friction; see above for 0.9), and of the box on anything but the
            yellow box.
        red_box_solref: MuJoCo ``solref`` (time constant [s], damping ratio) of all the red
            box's contacts (it has geom priority; the pair on the yellow box copies it).
            0.02 s, MuJoCo's default, is a stiff box (the paper's "stiff object"): the
            impact peaks at ~200 N on the 20 kg box under either controller, 75–125 N on the
            light ones. 0.05 and 0.1 s (a padded box) lower and widen it (B.3: 104 and 58 N);
            the force after it does not change (it is set by the arm's impedance).
        caster_solref: MuJoCo ``solref`` of the caster–floor contacts. The default 0.1 s
            (vs MuJoCo's 0.02 s) makes the casters sprung too; with the wheel suspension the
            drive wheels carry ~73 % of the weight at rest (736 of ~1010 N) and keep
            ~250–380 N each while the stalled base presses on the 20 kg box.
    """

    no_obstacle: bool = False
    base_size_m: _Vec3 = (0.8, 0.5, 0.3)
    base_mass_kg: float = 80.0
    base_top_z_m: float = 0.40
    base_xy_m: _Vec2 = (0.0, 0.0)
    wheel_radius_m: float = 0.10
    wheel_width_m: float = 0.05
    wheel_mass_kg: float = 2.0
    half_track_m: float = 0.25
    wheel_friction: float = 1.0
    wheel_armature_kg_m2: float = 0.1
    wheel_spring_N_per_m: float = 20000.0
    wheel_preload_N: float = 350.0
    wheel_travel_m: float = 0.02
    wheel_spring_damping_Ns_per_m: float = 1500.0
    caster_kind: str = "sphere"
    caster_radius_m: float = 0.03
    caster_width_m: float = 0.03
    caster_mass_kg: float = 0.3
    caster_friction: float = 1.0
    caster_x_m: float = 0.35
    caster_y_m: float = 0.20
    caster_solref: _Vec2 = (0.1, 1.0)
    arm_yaw_rad: float = -math.pi / 2
    table_xy_m: _Vec2 = (0.90, 0.70)
    table_size_m: _Vec3 = (1.20, 0.80, 0.02)  # underside 3 cm above the base top: the yawed base passes
    table_top_z_m: float = 0.45
    yellow_box_xy_m: _Vec2 = (0.90, 0.535)  # y 0.36–0.71 m: far edge 0.17 m past the red box's centre
    yellow_box_size_m: _Vec3 = (0.80, 0.35, 0.17)
    yellow_box_mass_kg: float = 25.0
    red_box_xy_m: _Vec2 = (0.90, 0.54)
    red_box_size_m: _Vec3 = (0.60, 0.36, 0.30)
    red_box_mass_kg: float = 2.5
    red_box_friction: float = 0.9
    robot_box_friction: float = 0.5
    red_box_solref: _Vec2 = (0.02, 1.0)

    def __post_init__(self) -> None:
        for name in (
            "base_size_m",
            "table_size_m",
            "yellow_box_size_m",
            "red_box_size_m",
        ):
            _check_positive(name, getattr(self, name))
        for name in (
            "base_mass_kg",
            "base_top_z_m",
            "wheel_radius_m",
            "wheel_width_m",
            "wheel_mass_kg",
            "wheel_armature_kg_m2",
            "wheel_preload_N",
            "wheel_travel_m",
            "wheel_spring_damping_Ns_per_m",
            "half_track_m",
            "caster_radius_m",
            "caster_width_m",
            "caster_mass_kg",
            "caster_x_m",
            "table_top_z_m",
            "yellow_box_mass_kg",
            "red_box_mass_kg",
        ):
            _check_positive(name, (getattr(self, name),))
        if not (math.isfinite(self.wheel_spring_N_per_m) and self.wheel_spring_N_per_m >= 0):
            raise ParameterError(
                "wheel_spring_N_per_m", f"got {self.wheel_spring_N_per_m!r}", "finite >= 0 (0: rigid)"
            )
        for name in ("caster_solref", "red_box_solref"):
            _check_positive(name, getattr(self, name))
        for name in ("base_xy_m", "table_xy_m", "yellow_box_xy_m", "red_box_xy_m"):
            _check_finite(name, getattr(self, name))
        _check_finite("arm_yaw_rad", (self.arm_yaw_rad,))
        if self.caster_kind not in CASTER_KINDS:
            raise ParameterError("caster_kind", f"got {self.caster_kind!r}", f"one of {CASTER_KINDS}")
        for name in ("wheel_friction", "red_box_friction", "robot_box_friction", "caster_friction"):
            mu = getattr(self, name)
            if not (math.isfinite(mu) and 0.0 <= mu <= 5.0):
                raise ParameterError(name, f"got {mu!r}", "0 <= μ <= 5")
        if self.base_top_z_m - self.base_size_m[2] < self.wheel_radius_m - 1e-9:
            raise ParameterError(
                "base_top_z_m",
                f"base bottom {self.base_top_z_m - self.base_size_m[2]:.3f} m is below the axle",
                "base_top_z_m - base_size_m[2] >= wheel_radius_m",
            )
        if not (math.isfinite(self.caster_y_m) and 0.0 <= self.caster_y_m <= self.base_size_m[1] / 2):
            raise ParameterError(
                "caster_y_m", f"got {self.caster_y_m!r}", "0 <= y <= half the base width [m]"
            )
        if self.caster_radius_m >= self.wheel_radius_m:
            raise ParameterError("caster_radius_m", f"got {self.caster_radius_m!r}", "< wheel_radius_m")

    @property
    def yellow_box_center_m(self) -> _Vec3:
        """Yellow box centre, standing on the table top [m]."""
        return (*self.yellow_box_xy_m, self.table_top_z_m + self.yellow_box_size_m[2] / 2)

    @property
    def red_box_center_m(self) -> _Vec3:
        """Initial red box centre, resting on the yellow box [m]."""
        top = self.table_top_z_m + self.yellow_box_size_m[2]
        return (*self.red_box_xy_m, top + self.red_box_size_m[2] / 2)

    @property
    def base_origin_m(self) -> _Vec3:
        """Initial base body origin (axle height, between the wheels) [m]."""
        return (*self.base_xy_m, self.wheel_radius_m)


def wmm_scene_xml(params: WMMSceneParams | None = None, *, no_obstacle: bool | None = None) -> str:
    """Complete MJCF of the mobile manipulator scene.

    Args:
        params: scene geometry; defaults to :class:`WMMSceneParams()`.
        no_obstacle: if given, overrides ``params.no_obstacle``.

    Returns:
        MJCF text: floor ``floor``; base body ``wmm_base`` (free joint ``wmm_base_free``)
        carrying wheels (hinges ``wheel_right``/``wheel_left``), casters (spheres, or passive
        wheels on hinges ``wmm_caster_<corner>_roll`` after the arm) and the FR3; unless
        ``no_obstacle``: table, yellow box geom ``support`` (welded) and red box body
        ``obstacle`` (free).
    """
    p = params if params is not None else WMMSceneParams()
    skip = p.no_obstacle if no_obstacle is None else no_obstacle
    arm_z = p.base_top_z_m - p.wheel_radius_m  # link0 height in the base body frame
    arm = arm_fragment((0.0, 0.0, arm_z), p.arm_yaw_rad)
    bx, by, bz = p.base_size_m
    robot_geom = f'contype="{ROBOT_CONTYPE}" conaffinity="{ROBOT_CONAFFINITY}"'
    base_com_z = arm_z - bz / 2
    caster_z = p.caster_radius_m - p.wheel_radius_m
    w2 = p.wheel_width_m / 2
    parts = [_header("wmm_scene", arm.defaults), _floor_xml()]
    parts.append(
        f'<body name="{BASE_BODY}" pos="{_f(p.base_origin_m)}">'
        f'<freejoint name="{BASE_JOINT}"/>'
        f'<inertial pos="0 0 {base_com_z:.10g}" mass="{p.base_mass_kg:.10g}" '
        f'diaginertia="{_f(_box_inertia(p.base_mass_kg, p.base_size_m))}"/>'
        f'<geom name="wmm_base_box" type="box" pos="0 0 {base_com_z:.10g}" '
        f'size="{bx / 2:.10g} {by / 2:.10g} {bz / 2:.10g}" {robot_geom} rgba="0.3 0.3 0.35 1"/>'
    )
    if p.caster_kind == "sphere":
        for tag, cx, cy in _caster_layout(p):
            parts.append(
                f'<geom name="wmm_caster_{tag}" type="sphere" size="{p.caster_radius_m:.10g}" '
                f'pos="{cx:.10g} {cy:.10g} {caster_z:.10g}" condim="1" friction="0 0 0" '
                f'priority="2" solref="{_f(p.caster_solref)}" '
                f'{robot_geom} rgba="0.1 0.1 0.1 1"/>'
            )
    for joint, y in ((WHEEL_JOINTS[0], -p.half_track_m), (WHEEL_JOINTS[1], p.half_track_m)):
        parts.append(f'<body name="{joint}_link" pos="0 {y:.10g} 0">')
        if p.wheel_spring_N_per_m > 0:
            # sprung drive wheel: slide joint z (up = compression), force k (springref − q)
            # pushes the wheel down with the preload at q = 0
            parts.append(
                f'<joint name="{suspension_joint(joint)}" type="slide" axis="0 0 1" '
                f'stiffness="{p.wheel_spring_N_per_m:.10g}" '
                f'springref="{-p.wheel_preload_N / p.wheel_spring_N_per_m:.10g}" '
                f'damping="{p.wheel_spring_damping_Ns_per_m:.10g}" '
                f'range="{-p.wheel_travel_m:.10g} {p.wheel_travel_m:.10g}"/>'
            )
        parts.append(
            f'<joint name="{joint}" type="hinge" axis="0 1 0" damping="0.01" '
            f'armature="{p.wheel_armature_kg_m2:.10g}"/>'
            f'<geom name="{joint}_geom" type="cylinder" fromto="0 {-w2:.10g} 0 0 {w2:.10g} 0" '
            f'size="{p.wheel_radius_m:.10g}" mass="{p.wheel_mass_kg:.10g}" condim="3" '
            f'friction="{p.wheel_friction:.10g} 0.005 0.0001" {robot_geom} '
            'rgba="0.1 0.1 0.1 1"/></body>'
        )
    parts.append(arm.body)
    if p.caster_kind == "fixed_wheel":
        # after the arm: the commanded joints keep their contiguous qpos/qvel addresses
        cw2 = p.caster_width_m / 2
        for tag, cx, cy in _caster_layout(p):
            parts.append(
                f'<body name="wmm_caster_{tag}_link" pos="{cx:.10g} {cy:.10g} {caster_z:.10g}">'
                f'<joint name="{caster_joint(tag)}" type="hinge" axis="0 1 0" damping="0.001"/>'
                f'<geom name="wmm_caster_{tag}" type="cylinder" '
                f'fromto="0 {-cw2:.10g} 0 0 {cw2:.10g} 0" size="{p.caster_radius_m:.10g}" '
                f'mass="{p.caster_mass_kg:.10g}" condim="3" '
                f'friction="{p.caster_friction:.10g} 0.005 0.0001" priority="2" '
                f'solref="{_f(p.caster_solref)}" {robot_geom} rgba="0.1 0.1 0.1 1"/></body>'
            )
    parts.append("</body>")
    if not skip:
        parts.append(_table_xml(p))
    wheel_act = "".join(
        f'<motor name="{a}" joint="{j}" gear="1" ctrllimited="false"/>'
        for j, a in zip(WHEEL_JOINTS, WHEEL_ACTUATORS, strict=True)
    )
    parts.append("</worldbody>")
    if not skip:
        # the red box on the yellow box: the paper's friction 0.9 through an explicit pair
        # (its automatic contact excluded); every other red-box contact, the robot's
        # included, takes the red box geom's own friction (robot_box_friction, priority)
        mu = p.red_box_friction
        parts.append(
            f'<contact><exclude body1="{OBSTACLE_BODY}" body2="yellow_box"/>'
            f'<pair geom1="{OBSTACLE_BODY}_geom" geom2="{SUPPORT_GEOM}" condim="3" '
            f'friction="{mu:.10g} {mu:.10g} 0.005 0.0001 0.0001" solref="{_f(p.red_box_solref)}"/>'
            "</contact>"
        )
    parts.append(f"<actuator>{wheel_act}{arm.actuators}</actuator></mujoco>")
    return "".join(parts)


def suspension_joint(wheel_joint: str) -> str:
    """Name of the passive suspension slide of a drive wheel (``wheel_spring_N_per_m`` > 0)."""
    return f"{wheel_joint}_suspension"


def caster_joint(tag: str) -> str:
    """Name of the passive rolling hinge of the fixed caster wheel at corner ``tag``."""
    return f"wmm_caster_{tag}_roll"


def caster_joints(p: WMMSceneParams) -> list[tuple[str, float, float]]:
    """(hinge name, x, y) of the passive caster wheels in the base frame; [] for spheres."""
    if p.caster_kind != "fixed_wheel":
        return []
    return [(caster_joint(tag), x, y) for tag, x, y in _caster_layout(p)]


def _caster_layout(p: WMMSceneParams) -> list[tuple[str, float, float]]:
    """(name suffix, x, y) of the casters: two on the centre line, or four at the corners."""
    x, y = p.caster_x_m, p.caster_y_m
    if y == 0.0:
        return [("front", x, 0.0), ("rear", -x, 0.0)]
    return [
        ("front_right", x, -y),
        ("front_left", x, y),
        ("rear_right", -x, -y),
        ("rear_left", -x, y),
    ]


def _table_xml(p: WMMSceneParams) -> str:
    tx, ty = p.table_xy_m
    sx, sy, th = p.table_size_m
    top = p.table_top_z_m
    leg = 0.03
    parts = [
        f'<geom name="table_top" class="env" type="box" pos="{tx:.10g} {ty:.10g} '
        f'{top - th / 2:.10g}" size="{sx / 2:.10g} {sy / 2:.10g} {th / 2:.10g}" '
        'rgba="0.55 0.4 0.25 1"/>'
    ]
    leg_h = (top - th) / 2
    for i, (lx, ly) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        parts.append(
            f'<geom name="table_leg{i}" class="env" type="box" '
            f'pos="{tx + lx * (sx / 2 - leg):.10g} {ty + ly * (sy / 2 - leg):.10g} {leg_h:.10g}" '
            f'size="{leg:.10g} {leg:.10g} {leg_h:.10g}" rgba="0.55 0.4 0.25 1"/>'
        )
    yx, yy, yz = p.yellow_box_center_m
    rx, ry, rz = p.red_box_center_m
    parts.append(
        f'<body name="yellow_box" pos="{yx:.10g} {yy:.10g} {yz:.10g}">'
        f'<inertial pos="0 0 0" mass="{p.yellow_box_mass_kg:.10g}" '
        f'diaginertia="{_f(_box_inertia(p.yellow_box_mass_kg, p.yellow_box_size_m))}"/>'
        f'<geom name="{SUPPORT_GEOM}" class="env" type="box" '
        f'size="{_f(tuple(s / 2 for s in p.yellow_box_size_m))}" rgba="0.95 0.8 0.1 1"/></body>'
    )
    parts.append(
        f'<body name="{OBSTACLE_BODY}" pos="{rx:.10g} {ry:.10g} {rz:.10g}">'
        f'<freejoint name="{OBSTACLE_BODY}_free"/>'
        f'<inertial pos="0 0 0" mass="{p.red_box_mass_kg:.10g}" '
        f'diaginertia="{_f(_box_inertia(p.red_box_mass_kg, p.red_box_size_m))}"/>'
        f'<geom name="{OBSTACLE_BODY}_geom" class="env" type="box" '
        f'size="{_f(tuple(s / 2 for s in p.red_box_size_m))}" '
        f'friction="{p.robot_box_friction:.10g} 0.005 0.0001" priority="1" '
        f'solref="{_f(p.red_box_solref)}" rgba="0.85 0.1 0.1 1"/></body>'
    )
    return "".join(parts)
