"""Parameter sets: the paper's values ship exactly; invalid values raise naming the field."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from controller_service.params import (
    ImpedanceParams,
    LimitParams,
    PDParams,
    RabicParams,
    load_params,
    load_shipped,
    shipped_param_names,
)
from rabic_contract.errors import ParameterError


def test_shipped_sets() -> None:
    assert shipped_param_names() == [
        "paper_fr3_pd",
        "paper_fr3_rabic",
        "paper_wmm_pd",
        "paper_wmm_rabic",
    ]


def test_paper_wmm_rabic_values() -> None:
    p = load_shipped("paper_wmm_rabic")
    assert isinstance(p, RabicParams)
    assert p.dof == 9
    assert p.impedance.Mr == (1.0,) * 9 and p.impedance.Br == (20.0,) * 9
    assert p.impedance.Kr == (1.0,) * 9 and p.impedance.tau_d == (0.0,) * 9
    assert p.k1 == (5.76, 5.76, 24, 3.6, 24, 24, 24, 24, 24)
    assert p.k2 == (7.7, 7.7, 32, 4.8, 32, 32, 32, 32, 32)
    assert p.rho_phi == (50.0,) * 9 and p.rho_psi == (0.1,) * 9
    assert p.sigma_phi == (0.005,) * 9 and p.sigma_psi == (0.005,) * 9
    assert p.D_hat == (1.0,) * 9


def test_paper_fr3_rabic_values() -> None:
    p = load_shipped("paper_fr3_rabic")
    assert isinstance(p, RabicParams)
    assert p.impedance.Br == (6.32, 20, 20, 35, 20, 20, 20)
    assert p.impedance.Kr == (10, 1, 1, 300, 1, 1, 1)
    assert p.k1 == (0.48, 0.84, 0.48, 0.84, 0.48, 0.48, 0.48)
    assert p.k2 == (0.64, 1.12, 0.64, 1.12, 0.64, 0.64, 0.64)
    assert p.rho_phi == (4, 20, 2, 20, 2, 2, 2)
    assert p.rho_psi == (0.05, 0.1, 0.05, 0.5, 0.05, 0.05, 0.05)
    assert p.sigma_phi == (0.001,) * 7 and p.sigma_psi == (0.001,) * 7
    assert p.l == 0.999
    assert p.limits.tau_rate_max_Nm_per_s == (1000.0,) * 7


def test_pd_sets() -> None:
    wmm = load_shipped("paper_wmm_pd")
    fr3 = load_shipped("paper_fr3_pd")
    assert isinstance(wmm, PDParams) and isinstance(fr3, PDParams)
    assert wmm.kp == (60, 60, 480, 600, 480, 480, 420, 480, 28.8)
    assert wmm.kd == (24, 24, 192, 96, 192, 192, 192, 156, 14.4)
    assert fr3.kp == (31.2, 9.6, 9.6, 16.8, 16.8, 16.8, 1.15)
    assert fr3.kd == (1.92, 0.96, 0.96, 0.96, 1.92, 1.92, 0.14)


def _rabic(**over: object) -> RabicParams:
    base: dict[str, object] = {
        "name": "t",
        "dof": 2,
        "impedance": ImpedanceParams(dof=2, Mr=(1.0, 1.0), Br=(20.0, 20.0), Kr=(1.0, 1.0), tau_d=(0.0, 0.0)),
        "limits": LimitParams(dof=2, tau_max_Nm=(10.0, 10.0)),
        "k1": (1.0, 1.0),
        "k2": (1.0, 1.0),
        "mu": (5.0, 5.0),
        "rho_phi": (1.0, 1.0),
        "rho_psi": (1.0, 1.0),
        "sigma_phi": (0.01, 0.01),
        "sigma_psi": (0.01, 0.01),
        "D_hat": (1.0, 1.0),
    }
    base.update(over)
    return RabicParams(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("override", "field", "allowed"),
    [
        ({"l": 0.5}, "l", "0.5 < l < 1"),
        ({"l": 1.0}, "l", "0.5 < l < 1"),
        ({"l": 0.3}, "l", "0.5 < l < 1"),
        ({"k1": (1.0, 0.0)}, "k1[1]", "> 0"),
        ({"k2": (-1.0, 1.0)}, "k2[0]", "> 0"),
        ({"rho_phi": (1.0,)}, "rho_phi", "exactly 2"),
        ({"mu": (math.nan, 1.0)}, "mu[0]", "finite"),
        ({"sigma_psi": (1.0, math.inf)}, "sigma_psi[1]", "finite"),
        ({"l1": -1}, "l1", "integer in [0, 8]"),
        ({"sign_mode": "sat"}, "sign_mode", "'sign' or 'tanh'"),
        ({"dof": 3}, "impedance.dof", "3"),
    ],
)
def test_invalid_rabic_params_raise(override: dict[str, object], field: str, allowed: str) -> None:
    with pytest.raises(ParameterError) as err:
        _rabic(**override)
    assert err.value.field == field
    assert allowed in str(err.value)


def test_invalid_impedance_and_limits() -> None:
    with pytest.raises(ParameterError, match=r"Br\[0\]"):
        ImpedanceParams(dof=1, Mr=(1.0,), Br=(0.0,), Kr=(1.0,), tau_d=(0.0,))
    with pytest.raises(ParameterError, match="tau_max_Nm"):
        LimitParams(dof=2, tau_max_Nm=(1.0, 2.0, 3.0))
    with pytest.raises(ParameterError, match="tau_rate_max"):
        LimitParams(dof=1, tau_max_Nm=(1.0,), tau_rate_max_Nm_per_s=(-5.0,))


def test_toml_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'name = "x"\nkind = "pd"\ndof = 2\n[gains]\nkp = [1, 2]\nkd = [1, 2]\ncolour = 3\n'
        "[limits]\ntau_max_Nm = 5\n"
    )
    with pytest.raises(ParameterError, match=r"gains\.colour: is unknown"):
        load_params(bad)
    bad.write_text('name = "x"\nkind = "lqr"\ndof = 2\n[gains]\n[limits]\ntau_max_Nm = 5\n')
    with pytest.raises(ParameterError, match="kind"):
        load_params(bad)
    bad.write_text("this is = = not toml")
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_params(bad)
    good = tmp_path / "good.toml"
    good.write_text(
        'name = "x"\nkind = "pd"\ndof = 2\n[gains]\nkp = 3\nkd = [1, 2]\n[limits]\ntau_max_Nm = 5\n'
    )
    p = load_params(good)
    assert isinstance(p, PDParams) and p.kp == (3.0, 3.0) and p.limits.tau_max_Nm == (5.0, 5.0)
