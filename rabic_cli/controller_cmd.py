"""`rabic controller`: the controller process."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from controller_service.base import Controller
from controller_service.node import ControllerNode, ControllerNodeConfig, StateHook
from controller_service.params import RabicParams
from rabic_contract.messages import StateMsg
from rabic_contract.proc import run_until_signal
from rabic_contract.zenoh_config import ZenohOptions, open_session
from rabic_scenarios.catalog import scenario_for
from rabic_scenarios.factories import build_controllers
from rabic_scenarios.lockstep import CONTROLLER_FIELDS
from rabic_scenarios.runlog import RunLog

log = logging.getLogger("rabic.controller")


@dataclass(frozen=True)
class ControllerRunConfig:
    """What `rabic controller` was asked to do."""

    robot_id: str
    controller: str = "rabic"
    scenario: str | None = None
    params_file: str | None = None
    controller_id: str = ""
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    steps: int | None = None
    align_first: bool = True
    meta_timeout_s: float = 10.0
    log_file: str | None = None
    rt: bool = False
    cpus: frozenset[int] = frozenset()


class ControllerRecorder:
    """Keeps the controller's side of every state 0..steps-1 (lock-step logs)."""

    def __init__(self, steps: int, dof: int, n_terms: int) -> None:
        self.log = RunLog(steps=steps, dof=dof, n_terms=n_terms)

    def __call__(self, msg: StateMsg, ctrl: Controller) -> None:
        k = msg.state.tick
        if k < self.log.steps:
            self.log.record_controller(k, ctrl)

    def save(self, path: str) -> None:
        """Write the controller fields to an .npz file."""
        np.savez(path, **{name: getattr(self.log, name) for name in CONTROLLER_FIELDS})


def run(cfg: ControllerRunConfig, on_state: StateHook | None = None) -> int:
    """Connect to the robot, check it, claim it and control it until a signal."""
    cid = cfg.controller_id or f"{cfg.controller}@{cfg.robot_id}"
    node_cfg = ControllerNodeConfig(
        robot_id=cfg.robot_id,
        controller_id=cid,
        steps=cfg.steps,
        align_first=cfg.align_first,
        meta_timeout_s=cfg.meta_timeout_s,
        rt=cfg.rt,
        rt_cpus=cfg.cpus,
    )
    with open_session(cfg.zenoh) as session:
        node = ControllerNode(session, node_cfg, on_state=on_state)
        meta = node.connect()
        scenario = scenario_for(meta.model if meta.model in ("fr3", "wmm") else "fr3", cfg.scenario)
        controllers = build_controllers(
            scenario.model, scenario.trajectory(), meta.period_s, cfg.params_file, cfg.controller
        )
        node.use(controllers, cfg.controller)
        recorder = None
        if cfg.log_file and cfg.steps:
            active = controllers[cfg.controller]
            params = getattr(active, "params", None)
            n_terms = params.n_terms if isinstance(params, RabicParams) else 1
            recorder = ControllerRecorder(cfg.steps, meta.dof, n_terms)
            node.on_state = recorder
        node.claim()
        log.info(
            "controller %r: %s (%s) on robot %r (%s, %d joints), trajectory of scenario %s",
            cid,
            cfg.controller,
            node.controller.params_name,
            meta.robot_id,
            meta.model,
            meta.dof,
            scenario.name,
        )
        try:
            served = run_until_signal(node.run, node.stop, name="control")
        finally:
            node.release()
            if recorder is not None and cfg.log_file:
                recorder.save(cfg.log_file)
        log.info(
            "controller stopped: %d states served, %d restarts, %d stale events, %d rejected, "
            "%d out of order, %d repeated",
            served,
            node.resets,
            node.stale_events,
            node.rejected.total,
            node.out_of_order,
            node.repeated,
        )
    return 0
