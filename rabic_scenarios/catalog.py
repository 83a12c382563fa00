"""The paper's scenarios A-D (Section 4) as data: the catalogue, the default scenario of
each model, and a scenario's initial robot state."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller_service.trajectories import (
    SineTrajectory,
    paper_fr3_trajectory,
    paper_wmm_trajectory,
)
from rabic_contract.errors import ParameterError


@dataclass(frozen=True, slots=True)
class Scenario:
    """One of the paper's runs.

    Attributes:
        name: ``A.1`` ... ``D``.
        model: ``"wmm"`` (9 DoF) or ``"fr3"`` (7 DoF).
        params: shipped controller parameter set.
        box_mass_kg: red-box mass (WMM) or obstacle mass (FR3) [kg].
        duration_s: run length [s].
        description: what the paper shows.
    """

    name: str
    model: str
    params: str
    box_mass_kg: float
    duration_s: float
    description: str

    @property
    def controller(self) -> str:
        """``"rabic"`` or ``"pd"``."""
        return "pd" if self.params.endswith("_pd") else "rabic"

    def trajectory(self) -> SineTrajectory:
        """The desired joint trajectory of the scenario."""
        return paper_wmm_trajectory() if self.model == "wmm" else paper_fr3_trajectory()


# A/B: the base keeps driving into the box until ~6.25 s; 6.5 s covers impact and aftermath.
# C/D: one period (20 s) of the joint-1 sweep.
WMM_DURATION_S = 6.5
FR3_DURATION_S = 20.0

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("A.1", "wmm", "paper_wmm_pd", 2.5, WMM_DURATION_S, "PD on the WMM, 2.5 kg red box"),
        Scenario("A.2", "wmm", "paper_wmm_pd", 5.0, WMM_DURATION_S, "PD on the WMM, 5 kg red box"),
        Scenario("A.3", "wmm", "paper_wmm_pd", 20.0, WMM_DURATION_S, "PD on the WMM, 20 kg red box"),
        Scenario("B.1", "wmm", "paper_wmm_rabic", 2.5, WMM_DURATION_S, "RABIC on the WMM, 2.5 kg"),
        Scenario("B.2", "wmm", "paper_wmm_rabic", 5.0, WMM_DURATION_S, "RABIC on the WMM, 5 kg"),
        Scenario("B.3", "wmm", "paper_wmm_rabic", 20.0, WMM_DURATION_S, "RABIC on the WMM, 20 kg"),
        Scenario("C", "fr3", "paper_fr3_pd", 1.766, FR3_DURATION_S, "PD on the FR3, 1.766 kg box"),
        Scenario("D", "fr3", "paper_fr3_rabic", 1.766, FR3_DURATION_S, "RABIC on the FR3, 1.766 kg"),
    )
}


def get_scenario(name: str) -> Scenario:
    """Look a scenario up by name, with a clear error listing the names that exist."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ParameterError("scenario", f"{name!r} is unknown", ", ".join(SCENARIOS)) from None


DEFAULT_SCENARIO = {"fr3": "D", "wmm": "B.3"}
"""The scene a model runs when no scenario is named."""


def scenario_for(model: str | None, name: str | None) -> Scenario:
    """The named scenario, or the model's default; checks they agree.

    Raises:
        ParameterError: an unknown scenario or model, or a scenario of another model.
    """
    if name:
        sc = get_scenario(name)
        if model and sc.model != model:
            raise ParameterError(
                "scenario",
                f"{name} runs on the {sc.model}, not the {model}",
                "a scenario of this model",
            )
        return sc
    if model not in DEFAULT_SCENARIO:
        raise ParameterError("model", f"{model!r} is unknown", ", ".join(DEFAULT_SCENARIO))
    return SCENARIOS[DEFAULT_SCENARIO[model]]


def initial_state(scenario: Scenario) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """q(0) = θd(0), q̇(0) = θ̇d(0) [rad, rad/s] (RABIC_NOTES.md: starting from rest kicks ~25 Nm)."""
    ev = scenario.trajectory().evaluator()
    ev.evaluate(0.0)
    return ev.q.copy(), ev.dq.copy()
