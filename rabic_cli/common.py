"""Shared CLI pieces: logging set-up, scenario defaults, controller construction."""

from __future__ import annotations

import logging
import sys

from controller_service.base import Controller, make_controller
from controller_service.params import ControllerParams, load_params, load_shipped
from controller_service.trajectories import SineTrajectory
from rabic_cli.scenarios import SCENARIOS, Scenario, get_scenario
from rabic_contract.errors import ParameterError, SchemaMismatch

DEFAULT_SCENARIO = {"fr3": "D", "wmm": "B.3"}
"""The scene a model runs when no scenario is named."""


def setup_logging(verbose: bool = False) -> None:
    """Log lines to stderr with the process role."""
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )


def scenario_for(model: str | None, name: str | None) -> Scenario:
    """The named scenario, or the model's default; checks they agree."""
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


def paper_params(model: str, kind: str) -> ControllerParams:
    """The paper's parameter set for a model and controller kind."""
    if kind not in ("rabic", "pd"):
        raise ParameterError("controller", f"{kind!r} is unknown", "rabic, pd")
    return load_shipped(f"paper_{model}_{kind}")


def build_controllers(
    model: str, trajectory: SineTrajectory, dt_s: float, params_file: str | None, active: str
) -> dict[str, Controller]:
    """RABIC and PD for ``model`` (``params_file`` replaces the active one's parameters)."""
    out: dict[str, Controller] = {}
    for kind in ("rabic", "pd"):
        params = paper_params(model, kind)
        if params_file and kind == active:
            params = load_params(params_file)
            if params.dof != trajectory.dof:
                raise SchemaMismatch(
                    f"the {model} robot has {trajectory.dof} joints, the parameters {params_file} "
                    f"have {params.dof}: use parameters for this robot"
                )
        out[kind] = make_controller(params, trajectory, dt_s)
    return out
