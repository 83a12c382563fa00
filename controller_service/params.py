"""Controller parameters as frozen dataclasses, loadable from TOML.

Per-joint gains are tuples of length ``dof``; in TOML a scalar is broadcast to every joint.
Every constructor validates its fields and raises :class:`ParameterError` naming the field
and the allowed range.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from rabic_contract.errors import ParameterError

Vector = tuple[float, ...]


def _vector(name: str, value: Any, dof: int, *, positive: bool, nonneg: bool = False) -> Vector:
    """Broadcast and validate a per-joint vector."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        value = (float(value),) * dof
    if not isinstance(value, Sequence) or isinstance(value, str):
        raise ParameterError(name, f"got {type(value).__name__}", f"a number or {dof} numbers")
    if len(value) != dof:
        raise ParameterError(name, f"has {len(value)} entries", f"exactly {dof} (one per joint)")
    out: list[float] = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ParameterError(f"{name}[{i}]", f"got {type(v).__name__}", "a finite number")
        fv = float(v)
        if not math.isfinite(fv):
            raise ParameterError(f"{name}[{i}]", f"is {fv}", "a finite number")
        if positive and fv <= 0.0:
            raise ParameterError(f"{name}[{i}]", f"is {fv}", "> 0")
        if nonneg and fv < 0.0:
            raise ParameterError(f"{name}[{i}]", f"is {fv}", ">= 0")
        out.append(fv)
    return tuple(out)


def _check_dof(dof: int) -> None:
    if isinstance(dof, bool) or not isinstance(dof, int) or dof < 1:
        raise ParameterError("dof", f"is {dof!r}", "an integer >= 1")


@dataclass(frozen=True, slots=True)
class ImpedanceParams:
    """Reference impedance model of Eq. 4, diagonal per joint.

    Attributes:
        Mr: desired inertia [kg m^2], > 0, shape (dof,).
        Br: desired damping [N m s/rad], > 0.
        Kr: desired stiffness [N m/rad], > 0.
        tau_d: desired joint torque [N m].
    """

    dof: int
    Mr: Vector
    Br: Vector
    Kr: Vector
    tau_d: Vector

    def __post_init__(self) -> None:
        _check_dof(self.dof)
        for name in ("Mr", "Br", "Kr"):
            object.__setattr__(self, name, _vector(name, getattr(self, name), self.dof, positive=True))
        object.__setattr__(self, "tau_d", _vector("tau_d", self.tau_d, self.dof, positive=False))


@dataclass(frozen=True, slots=True)
class LimitParams:
    """Torque limits applied by the controller before a command leaves it.

    Attributes:
        tau_max_Nm: symmetric saturation per joint [N m], > 0.
        tau_rate_max_Nm_per_s: rate limit per joint [N m/s], > 0; ``inf`` disables it.
    """

    dof: int
    tau_max_Nm: Vector
    tau_rate_max_Nm_per_s: Vector | None = None

    def __post_init__(self) -> None:
        _check_dof(self.dof)
        object.__setattr__(
            self, "tau_max_Nm", _vector("tau_max_Nm", self.tau_max_Nm, self.dof, positive=True)
        )
        rate = self.tau_rate_max_Nm_per_s
        if rate is None:
            rate = (math.inf,) * self.dof
        if isinstance(rate, int | float) and not isinstance(rate, bool):
            rate = (float(rate),) * self.dof
        if not isinstance(rate, Sequence) or len(rate) != self.dof:
            raise ParameterError("tau_rate_max_Nm_per_s", f"is {rate!r}", f"{self.dof} numbers")
        for i, r in enumerate(rate):
            if isinstance(r, bool) or not isinstance(r, int | float) or math.isnan(r) or r <= 0:
                raise ParameterError(f"tau_rate_max_Nm_per_s[{i}]", f"is {r!r}", "> 0 or inf")
        object.__setattr__(self, "tau_rate_max_Nm_per_s", tuple(float(r) for r in rate))

    @property
    def rate_limited(self) -> bool:
        """Whether any joint has a finite rate limit."""
        return any(math.isfinite(r) for r in self.tau_rate_max_Nm_per_s or ())


SignMode = Literal["sign", "tanh"]
AntiWindup = Literal["none", "integrator", "conditional"]
ANTI_WINDUP_MODES: tuple[AntiWindup, ...] = ("none", "integrator", "conditional")


@dataclass(frozen=True, slots=True)
class RabicParams:
    """RABIC gains (Eqs. 6-10) with the corrections of RABIC_NOTES.md.

    Attributes:
        name: name of the parameter set (shown in telemetry).
        dof: number of joints n.
        impedance: reference impedance model (Eq. 4).
        limits: torque limits.
        k1, k2: backstepping gains, > 0, shape (dof,).
        mu: error filter gain μ in ξ2 = ė + μe [1/s], > 0.
        rho_phi, rho_psi: adaptation rates ρφ, ρψ, > 0.
        sigma_phi, sigma_psi: leakage σφ, σψ [1/s], > 0.
        D_hat: diagonal nominal inertia D̂ [kg m^2], > 0.
        l: finite-time exponent, in (1/2, 1) (RABIC_NOTES.md item 2).
        l1, l2: Taylor orders of the ∫ξ2 and ξ2 terms, >= 0 (Eq. 8).
        eps: regulariser of |ξ1|^(2(l-1)) at ξ1 = 0, > 0.
        anti_windup: what is frozen on a joint whose command the controller's limiter
            changed this tick (saturation or rate limit):

            - ``"none"``: nothing; Eqs. 9-10 and ∫e integrate whatever the actuator does
              (the paper, literally).
            - ``"integrator"``: ∫e only, in either direction (the first implementation's
              behaviour; φ̂ and ψ̂ still integrate).
            - ``"conditional"`` (default): conditional integration on that joint. The
              adaptation terms ``ρφ z γ`` and ``ρψ |z|`` are dropped while they would drive
              the command further past the limit it hit (``(v − τ) z > 0``, ``v`` the law's
              unclipped output, ``τ`` the limited one), and ∫e likewise while
              ``(v − τ) e > 0``; the leakage ``−σ φ̂``, ``−σ ψ̂`` keeps acting. Why: Eq. 11's
              proof substitutes the designed torque into Eq. 2; on a clipped joint the plant
              sees ``τ`` instead, ż gains ``(v − τ)/D̂``, which has the sign of z there, and
              V̇ loses its bound whatever the estimates do. Integrating then only moves φ̂, ψ̂
              (their part of V grows like ``ρ ∫ z²``) without changing the applied torque,
              and the wound-up estimates act as a large wrong torque when the joint leaves
              the limit (the first-round B.3 wheel: φ̂ to 1280, 1.35 in free space). Frozen,
              the estimates' part of V cannot grow during saturation (leakage only shrinks
              it), and outside the clipped set the law and the proof are the paper's.
              A joint held at a limit by a z of the other sign keeps adapting, which brings
              it back off the limit. No gain to choose (unlike back-calculation) and no bound
              to guess (unlike projection, ``phi_bound``, which winds up to its bound).

            TOML also takes the booleans of older files: ``true`` = ``"integrator"``,
            ``false`` = ``"none"``.
        phi_bound: optional bound on |φ̂| (elementwise clamp); ``inf`` = none.
        sign_mode: ``"sign"`` (the paper) or ``"tanh"`` (boundary layer).
        boundary_layer: width ϵ of ``tanh(z/ϵ)`` when ``sign_mode == "tanh"``.
    """

    name: str
    dof: int
    impedance: ImpedanceParams
    limits: LimitParams
    k1: Vector
    k2: Vector
    mu: Vector
    rho_phi: Vector
    rho_psi: Vector
    sigma_phi: Vector
    sigma_psi: Vector
    D_hat: Vector
    l: float = 0.999  # noqa: E741 - the paper's name
    l1: int = 1
    l2: int = 1
    eps: float = 1e-6
    anti_windup: AntiWindup = "conditional"
    phi_bound: float = math.inf
    sign_mode: SignMode = "sign"
    boundary_layer: float = 0.01

    def __post_init__(self) -> None:
        _check_dof(self.dof)
        if self.impedance.dof != self.dof:
            raise ParameterError("impedance.dof", f"is {self.impedance.dof}", f"{self.dof}")
        if self.limits.dof != self.dof:
            raise ParameterError("limits.dof", f"is {self.limits.dof}", f"{self.dof}")
        for name in ("k1", "k2", "mu", "rho_phi", "rho_psi", "sigma_phi", "sigma_psi", "D_hat"):
            object.__setattr__(self, name, _vector(name, getattr(self, name), self.dof, positive=True))
        if isinstance(self.l, bool) or not isinstance(self.l, int | float):
            raise ParameterError("l", f"is {self.l!r}", "a number in (0.5, 1)")
        if not (0.5 < self.l < 1.0):
            raise ParameterError("l", f"is {self.l}", "0.5 < l < 1 (RABIC_NOTES.md item 2)")
        for name in ("l1", "l2"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 8:
                raise ParameterError(name, f"is {v!r}", "an integer in [0, 8]")
        if not (isinstance(self.eps, int | float) and math.isfinite(self.eps) and self.eps > 0):
            raise ParameterError("eps", f"is {self.eps!r}", "a finite number > 0")
        if math.isnan(self.phi_bound) or self.phi_bound <= 0:
            raise ParameterError("phi_bound", f"is {self.phi_bound!r}", "> 0 or inf")
        if isinstance(self.anti_windup, bool):  # older parameter files
            object.__setattr__(self, "anti_windup", "integrator" if self.anti_windup else "none")
        if self.anti_windup not in ANTI_WINDUP_MODES:
            raise ParameterError(
                "anti_windup", f"is {self.anti_windup!r}", "'none', 'integrator' or 'conditional'"
            )
        if self.sign_mode not in ("sign", "tanh"):
            raise ParameterError("sign_mode", f"is {self.sign_mode!r}", "'sign' or 'tanh'")
        if not (math.isfinite(self.boundary_layer) and self.boundary_layer > 0):
            raise ParameterError("boundary_layer", f"is {self.boundary_layer!r}", "> 0")

    @property
    def n_terms(self) -> int:
        """Length of the regressor γ per joint: 1 + l1 + l2."""
        return 1 + self.l1 + self.l2


@dataclass(frozen=True, slots=True)
class PDParams:
    """PD baseline: τ = kp (θd − θ) + kd (θ̇d − θ̇).

    Attributes:
        kp: proportional gains [N m/rad], > 0.
        kd: derivative gains [N m s/rad], > 0.
    """

    name: str
    dof: int
    limits: LimitParams
    kp: Vector
    kd: Vector

    def __post_init__(self) -> None:
        _check_dof(self.dof)
        if self.limits.dof != self.dof:
            raise ParameterError("limits.dof", f"is {self.limits.dof}", f"{self.dof}")
        object.__setattr__(self, "kp", _vector("kp", self.kp, self.dof, positive=True))
        object.__setattr__(self, "kd", _vector("kd", self.kd, self.dof, positive=True))


ControllerParams = RabicParams | PDParams


_RABIC_GAINS = (
    "k1", "k2", "mu", "rho_phi", "rho_psi", "sigma_phi", "sigma_psi", "D_hat",
    "l", "l1", "l2", "eps", "anti_windup", "phi_bound", "sign_mode", "boundary_layer",
)  # fmt: skip
_TOP = ("name", "kind", "dof", "description", "impedance", "limits", "gains")
_IMPEDANCE = ("Mr", "Br", "Kr", "tau_d")
_LIMITS = ("tau_max_Nm", "tau_rate_max_Nm_per_s")
_PD_GAINS = ("kp", "kd")


def _reject_unknown(section: str, table: Mapping[str, Any], allowed: Sequence[str]) -> None:
    for key in table:
        if key not in allowed:
            raise ParameterError(f"{section}.{key}" if section else key, "is unknown", ", ".join(allowed))


def _table(data: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    value = data.get(key)
    if not isinstance(value, Mapping):
        raise ParameterError(key, "is missing or not a table", f"a [{key}] table")
    return value


def params_from_mapping(data: Mapping[str, Any]) -> ControllerParams:
    """Build parameters from a parsed TOML document.

    Raises:
        ParameterError: on unknown keys, missing tables or invalid values.
    """
    _reject_unknown("", data, _TOP)
    kind = data.get("kind")
    name = data.get("name")
    dof = data.get("dof")
    if not isinstance(name, str) or not name:
        raise ParameterError("name", f"is {name!r}", "a non-empty string")
    if not isinstance(dof, int):
        raise ParameterError("dof", f"is {dof!r}", "an integer >= 1")
    limits_t = _table(data, "limits")
    _reject_unknown("limits", limits_t, _LIMITS)
    limits = LimitParams(dof=dof, **limits_t)
    gains = _table(data, "gains")
    if kind == "pd":
        _reject_unknown("gains", gains, _PD_GAINS)
        try:
            return PDParams(name=name, dof=dof, limits=limits, **gains)
        except TypeError as exc:
            raise ParameterError("gains", str(exc), "kp and kd") from None
    if kind == "rabic":
        _reject_unknown("gains", gains, _RABIC_GAINS)
        imp_t = _table(data, "impedance")
        _reject_unknown("impedance", imp_t, _IMPEDANCE)
        try:
            impedance = ImpedanceParams(dof=dof, **imp_t)
            return RabicParams(name=name, dof=dof, impedance=impedance, limits=limits, **gains)
        except TypeError as exc:
            raise ParameterError("gains", str(exc), ", ".join(_RABIC_GAINS)) from None
    raise ParameterError("kind", f"is {kind!r}", "'rabic' or 'pd'")


def load_params(path: str | Path) -> ControllerParams:
    """Load a parameter file (TOML)."""
    with open(path, "rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(str(path), f"is not valid TOML ({exc})", "a TOML file") from None
    return params_from_mapping(data)


def shipped_param_names() -> list[str]:
    """Names of the parameter sets shipped with the package."""
    root = resources.files("controller_service") / "params"
    return sorted(p.name.removesuffix(".toml") for p in root.iterdir() if p.name.endswith(".toml"))


def load_shipped(name: str) -> ControllerParams:
    """Load a shipped parameter set by name (e.g. ``"paper_fr3_rabic"``)."""
    root = resources.files("controller_service") / "params"
    res = root / f"{name}.toml"
    if not res.is_file():
        raise ParameterError("params", f"{name!r} is not shipped", ", ".join(shipped_param_names()))
    return params_from_mapping(tomllib.loads(res.read_text()))
