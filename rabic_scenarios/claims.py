"""The paper's qualitative results as named predicates on the metrics of scenario runs.

Each claim encodes one sentence of the paper (Section 4) with the thresholds of issue 11
("Paper fidelity ... Done when"), and reads nothing but ``metrics.json`` content (the dicts
:func:`rabic_scenarios.runner.run_inprocess` returns), so the same predicates judge a single
run, the acceptance tests and every point of a parameter sweep. A claim returns a
:class:`ClaimResult`: whether it holds, and the figures it compared with their bounds, so a
report can say why a point fails.

:data:`CLAIMS` lists them with the scenarios each one reads (its *roles*);
:func:`evaluate` runs every claim whose scenarios are present.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

Metrics = Mapping[str, Any]

# thresholds (issue 11, "Done when")
PUSHED_M = 0.01  # a box moved more than 1 cm was pushed
LEFT_IN_PLACE_M = 0.01  # RABIC leaves the 20 kg box within 1 cm
FR3_LEFT_IN_PLACE_M = 0.003  # RABIC leaves the FR3 obstacle within 3 mm
KEEPS_PRESSING_RATIO = 0.5  # PD: last-1-s mean force >= 50 % of the post-impact mean
FIRST_SECOND_RATIO = 0.5  # RABIC: mean over [impact + 0.1, impact + 1.1] s <= 50 % of the impact peak
SECOND_SECOND_RATIO = 0.25  # ... over [impact + 1.1, impact + 2.1] s <= 25 %
FINAL_RATIO = 0.05  # ... over the last 0.5 s <= 5 %
IMPACT_LIKE_PD = (0.5, 1.5)  # B.3's impact peak within 0.5-1.5x A.3's
PRESSES_LESS_RATIO = 0.25  # B.3's mean from impact + 0.1 s to the end <= 25 % of A.3's
PHI_HAT_MAX = 50.0
PSI_HAT_MAX = 5.0
COUNTED_RATIO = 0.9  # torque_limited_steps >= 90 % of the steps at the limit
FREE_SPACE_RMS_RAD = 0.02
SWEEP_PUSH_DELAY_S = 0.5  # C's |τext,1| peak >= 0.5 s after its first contact
RELAX_RATIO = 0.75  # D's mean |τext,1| over [peak + 0.5, peak + 3] s <= 75 % of its peak
PAPER_C_PEAK_NM = 5.025
PAPER_D_PEAK_NM = 4.578
PAPER_PEAK_TOLERANCE = 0.35  # peaks within ±35 % of the paper's
D_OVER_C_MAX = 1.05


@dataclass(frozen=True, slots=True)
class Figure:
    """One comparison: ``value`` against ``bound`` (``op`` in ``<=``, ``>=``, ``<``, ``>``, ``==``).

    Attributes:
        name: what the value is (a metrics key, or an expression of keys).
        value: the measured value (None when the metrics lack it).
        op: the comparison.
        bound: the threshold.
        holds: whether ``value op bound``.
    """

    name: str
    value: float | bool | None
    op: str
    bound: float | bool
    holds: bool

    def text(self) -> str:
        """``name = value op bound`` with a check mark."""
        v = (
            "–"
            if self.value is None
            else (f"{self.value:.4g}" if isinstance(self.value, float) else str(self.value))
        )
        b = f"{self.bound:.4g}" if isinstance(self.bound, float) else str(self.bound)
        return f"{'✓' if self.holds else '✗'} {self.name} = {v} {self.op} {b}"


@dataclass(frozen=True, slots=True)
class ClaimResult:
    """The verdict of one claim.

    Attributes:
        name: the claim's name.
        holds: every figure holds.
        figures: the comparisons made.
        scenarios: the scenarios it read.
        paper: the sentence of the paper it encodes.
    """

    name: str
    holds: bool
    figures: tuple[Figure, ...]
    scenarios: tuple[str, ...] = ()
    paper: str = ""

    def failing(self) -> tuple[Figure, ...]:
        """The figures that do not hold."""
        return tuple(f for f in self.figures if not f.holds)

    def text(self) -> str:
        """One line: the verdict and every figure."""
        figs = "; ".join(f.text() for f in self.figures)
        return f"{'PASS' if self.holds else 'FAIL'} {self.name} [{', '.join(self.scenarios)}]: {figs}"


_OPS: dict[str, Callable[[float, float], bool]] = {
    "<=": lambda a, b: a <= b,
    ">=": lambda a, b: a >= b,
    "<": lambda a, b: a < b,
    ">": lambda a, b: a > b,
    "==": lambda a, b: a == b,
}


def _fig(name: str, value: Any, op: str, bound: float | bool) -> Figure:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return Figure(name, None, op, bound, False)
    v: float | bool = value if isinstance(value, bool) else float(value)
    return Figure(name, v, op, bound, bool(_OPS[op](v, bound)))


def _result(name: str, figures: Sequence[Figure], scenarios: Sequence[str], paper: str) -> ClaimResult:
    return ClaimResult(name, all(f.holds for f in figures), tuple(figures), tuple(scenarios), paper)


def _ratio(a: Any, b: Any) -> float | None:
    if a is None or b is None:
        return None
    return float(a) / float(b) if float(b) > 0 else (math.inf if float(a) > 0 else 0.0)


def _name(m: Metrics) -> str:
    return str(m.get("scenario", "?"))


# ---------------------------------------------------------------------------------- WMM, A


def pd_knocks_light_box_over(a: Metrics) -> ClaimResult:
    """A.1, A.2: the light box is knocked over (tilted past 45° or off its support)."""
    return _result(
        "pd_knocks_light_box_over",
        [_fig("box_toppled", a.get("box_toppled"), "==", True)],
        [_name(a)],
        "In Scenarios A.1 and A.2, the red box falls due to the impact",
    )


def pd_pushes_heavy_box_without_toppling(a: Metrics) -> ClaimResult:
    """A.3: the 20 kg box is pushed by more than 1 cm and not knocked over."""
    return _result(
        "pd_pushes_heavy_box_without_toppling",
        [
            _fig("box_displacement_m", a.get("box_displacement_m"), ">", PUSHED_M),
            _fig("box_toppled", a.get("box_toppled"), "==", False),
        ],
        [_name(a)],
        "whereas in Scenario A.3, the box is pushed",
    )


def pd_keeps_pressing_heavy_box(a: Metrics) -> ClaimResult:
    """A.3: PD still presses at the end: last-1-s mean force >= 50 % of the post-impact mean."""
    ratio = _ratio(a.get("last_1s_mean_force_N"), a.get("post_impact_mean_force_N"))
    return _result(
        "pd_keeps_pressing_heavy_box",
        [_fig("last_1s_mean_force_N / post_impact_mean_force_N", ratio, ">=", KEEPS_PRESSING_RATIO)],
        [_name(a)],
        "the robot lacks sufficient actuation power to sustain the motion and overcome friction"
        " (PD interprets the contact force as a disturbance and continues attempting to follow)",
    )


# ---------------------------------------------------------------------------------- WMM, B


def rabic_force_falls_after_impact(b: Metrics) -> ClaimResult:
    """Every B run: after the impact peak the force only falls.

    Max after impact + 0.2 s <= the impact peak; mean over [impact + 0.1, impact + 1.1] s
    <= 50 % of it, over [impact + 1.1, impact + 2.1] s <= 25 %, over the last 0.5 s <= 5 %.
    """
    peak = b.get("impact_peak_force_N")
    return _result(
        "rabic_force_falls_after_impact",
        [
            _fig("impact_peak_force_N", peak, ">", 0.0),
            _fig(
                "post_impact_max_force_N / impact_peak",
                _ratio(b.get("post_impact_max_force_N"), peak),
                "<=",
                1.0,
            ),
            _fig(
                "post_impact_mean_force_N / impact_peak",
                _ratio(b.get("post_impact_mean_force_N"), peak),
                "<=",
                FIRST_SECOND_RATIO,
            ),
            _fig(
                "second_post_impact_mean_force_N / impact_peak",
                _ratio(b.get("second_post_impact_mean_force_N"), peak),
                "<=",
                SECOND_SECOND_RATIO,
            ),
            _fig(
                "final_contact_force_N / impact_peak",
                _ratio(b.get("final_contact_force_N"), peak),
                "<=",
                FINAL_RATIO,
            ),
        ],
        [_name(b)],
        "an initial contact force peak due to the sudden impact ... with a significantly smaller"
        " subsequent force ... the contact forces rapidly decrease and eventually approach zero",
    )


def rabic_impact_peak_like_pd(a: Metrics, b: Metrics) -> ClaimResult:
    """B.3's impact peak is within 0.5-1.5x A.3's (the impact itself is not controlled away)."""
    ratio = _ratio(b.get("impact_peak_force_N"), a.get("impact_peak_force_N"))
    lo, hi = IMPACT_LIKE_PD
    return _result(
        "rabic_impact_peak_like_pd",
        [
            _fig("impact peak RABIC / PD", ratio, ">=", lo),
            _fig("impact peak RABIC / PD", ratio, "<=", hi),
        ],
        [_name(a), _name(b)],
        "an initial contact force peak due to the sudden impact, similar to the PD control case",
    )


def rabic_presses_less_than_pd(a: Metrics, b: Metrics) -> ClaimResult:
    """B.3 vs A.3: mean force from impact + 0.1 s to the end <= 25 % of PD's."""
    ratio = _ratio(b.get("post_impact_mean_force_to_end_N"), a.get("post_impact_mean_force_to_end_N"))
    return _result(
        "rabic_presses_less_than_pd",
        [_fig("post_impact_mean_force_to_end_N RABIC / PD", ratio, "<=", PRESSES_LESS_RATIO)],
        [_name(a), _name(b)],
        "similar to the PD control case but with a significantly smaller subsequent force",
    )


def rabic_leaves_heavy_box_in_place(b: Metrics) -> ClaimResult:
    """B.3: the 20 kg box is neither toppled nor moved by 1 cm or more."""
    return _result(
        "rabic_leaves_heavy_box_in_place",
        [
            _fig("box_toppled", b.get("box_toppled"), "==", False),
            _fig("box_displacement_m", b.get("box_displacement_m"), "<", LEFT_IN_PLACE_M),
        ],
        [_name(b)],
        "for heavier boxes, it limits force growth by relaxing trajectory tracking",
    )


def rabic_adaptation_bounded(b: Metrics) -> ClaimResult:
    """Every B run: max |φ̂| <= 50 and max ψ̂ <= 5 on every joint (no wind-up)."""
    amax = b.get("adaptive_max_abs") or {}
    phi = max(amax.get("phi_hat") or [math.nan])
    psi = max(amax.get("psi_hat") or [math.nan])
    return _result(
        "rabic_adaptation_bounded",
        [_fig("max |φ̂|", phi, "<=", PHI_HAT_MAX), _fig("max ψ̂", psi, "<=", PSI_HAT_MAX)],
        [_name(b)],
        "Even after strong collisions, the control remains smooth, while adaptive parameters"
        " adjust continuously",
    )


# ---------------------------------------------------------------------------------- any run


def saturation_counted(m: Metrics) -> ClaimResult:
    """``torque_limited_steps`` >= 90 % of the steps at which the applied torque sits at its limit."""
    limited = m.get("torque_limited_steps")
    at = m.get("torque_at_limit_steps")
    figures: list[Figure] = []
    if not isinstance(limited, list) or not isinstance(at, list):
        figures.append(_fig("torque_limited_steps per joint", None, ">=", COUNTED_RATIO))
    else:
        names = m.get("joint_names") or [str(j) for j in range(len(at))]
        for name, n_lim, n_at in zip(names, limited, at, strict=False):
            if n_at:
                figures.append(
                    _fig(f"torque_limited_steps / at limit [{name}]", n_lim / n_at, ">=", COUNTED_RATIO)
                )
        if not figures:
            figures.append(_fig("steps at a limit", 0.0, ">=", 0.0))
    return _result(
        "saturation_counted", figures, [_name(m)], "(issue 11: saturation counted where it happens)"
    )


def _arm_joints(m: Metrics) -> list[int]:
    n = len(m.get("joint_names") or [])
    return list(range(2, n)) if m.get("robot") == "wmm" else list(range(n))


def rabic_tracks_in_free_space(m: Metrics) -> ClaimResult:
    """Free space (no obstacle): RMS of θr − θ < 0.02 rad on every arm joint."""
    rms = (m.get("tracking_rms_rad") or {}).get("ref") or []
    names = m.get("joint_names") or []
    figures = [
        _fig(
            f"RMS θr − θ [{names[j] if j < len(names) else j}]",
            rms[j] if j < len(rms) else None,
            "<",
            FREE_SPACE_RMS_RAD,
        )
        for j in _arm_joints(m)
    ]
    figures.append(_fig("peak_contact_force_N", m.get("peak_contact_force_N"), "==", 0.0))
    return _result(
        "rabic_tracks_in_free_space",
        figures,
        [_name(m) + " (free)"],
        "maintaining small inner-loop tracking errors",
    )


# ---------------------------------------------------------------------------------- FR3, C/D


def fr3_box_pushed_by_pd_not_rabic(c: Metrics, d: Metrics) -> ClaimResult:
    """C pushes the obstacle by >= 1 cm; D moves it by <= 3 mm."""
    return _result(
        "fr3_box_pushed_by_pd_not_rabic",
        [
            _fig("C box_displacement_m", c.get("box_displacement_m"), ">=", PUSHED_M),
            _fig("D box_displacement_m", d.get("box_displacement_m"), "<=", FR3_LEFT_IN_PLACE_M),
        ],
        [_name(c), _name(d)],
        "the robot can no longer push the box as it did under PD control",
    )


def d_collision_torque_relaxes_c_does_not(c: Metrics, d: Metrics) -> ClaimResult:
    """Joint 1's collision torque: D's relaxes after its peak, C's keeps rising after contact.

    D: mean |τext,1| over [peak + 0.5, peak + 3] s <= 75 % of its peak (the paper: −4.578 Nm,
    then below −3.25 Nm, 71 %). C: the |τext,1| peak comes >= 0.5 s after the first contact,
    i.e. it is PD's push building up as the sweep runs on, not the impact.
    """
    rd = _ratio(
        (d.get("tau_ext_settled_mean_abs_Nm") or [None])[0], (d.get("peak_abs_tau_ext_Nm") or [None])[0]
    )
    t_peak = (c.get("peak_abs_tau_ext_time_s") or [None])[0]
    t_hit = c.get("impact_time_s")
    delay = None if t_peak is None or t_hit is None else float(t_peak) - float(t_hit)
    return _result(
        "d_collision_torque_relaxes_c_does_not",
        [
            _fig("D joint-1 mean |τext| [peak + 0.5, peak + 3] s / peak", rd, "<=", RELAX_RATIO),
            _fig("C joint-1 |τext| peak time − impact_time_s [s]", delay, ">=", SWEEP_PUSH_DELAY_S),
        ],
        [_name(c), _name(d)],
        "the PD controller ignores contact forces, causing the torque to increase again after an"
        " initial decrease ... [RABIC:] Thereafter, the external torques decrease below −3.25 Nm",
    )


def fr3_collision_torque_peaks_like_paper(c: Metrics, d: Metrics) -> ClaimResult:
    """Joint-1 |τext| peaks within ±35 % of the paper's (C 5.025, D 4.578 Nm); D's <= 1.05x C's."""
    pc = (c.get("peak_abs_tau_ext_Nm") or [None])[0]
    pd = (d.get("peak_abs_tau_ext_Nm") or [None])[0]
    tol = PAPER_PEAK_TOLERANCE
    return _result(
        "fr3_collision_torque_peaks_like_paper",
        [
            _fig("C joint-1 |τext| peak [Nm]", pc, ">=", PAPER_C_PEAK_NM * (1 - tol)),
            _fig("C joint-1 |τext| peak [Nm]", pc, "<=", PAPER_C_PEAK_NM * (1 + tol)),
            _fig("D joint-1 |τext| peak [Nm]", pd, ">=", PAPER_D_PEAK_NM * (1 - tol)),
            _fig("D joint-1 |τext| peak [Nm]", pd, "<=", PAPER_D_PEAK_NM * (1 + tol)),
            _fig("D / C joint-1 peak", _ratio(pd, pc), "<=", D_OVER_C_MAX),
        ],
        [_name(c), _name(d)],
        "the peak impact torque is −5.025 Nm at joint 1 ... the peak collision-induced joint"
        " torque is −4.578 Nm",
    )


# ---------------------------------------------------------------------------------- registry


@dataclass(frozen=True, slots=True)
class ClaimSpec:
    """A claim and the scenario runs it reads, in its arguments' order.

    Attributes:
        predicate: the claim.
        roles: scenario names (``"B.1-free"`` for the free-space run of B.1).
    """

    predicate: Callable[..., ClaimResult]
    roles: tuple[str, ...]

    @property
    def name(self) -> str:
        """The claim's name."""
        return self.predicate.__name__


CLAIMS: tuple[ClaimSpec, ...] = (
    ClaimSpec(pd_knocks_light_box_over, ("A.1",)),
    ClaimSpec(pd_knocks_light_box_over, ("A.2",)),
    ClaimSpec(pd_pushes_heavy_box_without_toppling, ("A.3",)),
    ClaimSpec(pd_keeps_pressing_heavy_box, ("A.3",)),
    ClaimSpec(rabic_force_falls_after_impact, ("B.1",)),
    ClaimSpec(rabic_force_falls_after_impact, ("B.2",)),
    ClaimSpec(rabic_force_falls_after_impact, ("B.3",)),
    ClaimSpec(rabic_impact_peak_like_pd, ("A.3", "B.3")),
    ClaimSpec(rabic_presses_less_than_pd, ("A.3", "B.3")),
    ClaimSpec(rabic_leaves_heavy_box_in_place, ("B.3",)),
    ClaimSpec(rabic_adaptation_bounded, ("B.1",)),
    ClaimSpec(rabic_adaptation_bounded, ("B.2",)),
    ClaimSpec(rabic_adaptation_bounded, ("B.3",)),
    *(ClaimSpec(saturation_counted, (n,)) for n in ("A.1", "A.2", "A.3", "B.1", "B.2", "B.3", "C", "D")),
    ClaimSpec(fr3_box_pushed_by_pd_not_rabic, ("C", "D")),
    ClaimSpec(d_collision_torque_relaxes_c_does_not, ("C", "D")),
    ClaimSpec(fr3_collision_torque_peaks_like_paper, ("C", "D")),
    ClaimSpec(rabic_tracks_in_free_space, ("B.1-free",)),
    ClaimSpec(rabic_tracks_in_free_space, ("D-free",)),
)
"""Every claim with the runs it reads (issue 11's "Done when")."""


def evaluate(runs: Mapping[str, Metrics], claims: Sequence[ClaimSpec] = CLAIMS) -> list[ClaimResult]:
    """Every claim whose runs are all in ``runs`` (keyed by scenario name, ``-free`` suffix)."""
    return [
        spec.predicate(*(runs[r] for r in spec.roles))
        for spec in claims
        if all(r in runs for r in spec.roles)
    ]
