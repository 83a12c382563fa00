"""Valid sample messages of every kind, and a table of their fields, for the codec tests."""

from __future__ import annotations

import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from rabic_contract import codec
from rabic_contract.clock import LatencySummary
from rabic_contract.messages import (
    CommandMsg,
    ControlMsg,
    ControlReply,
    HealthMsg,
    MetaMsg,
    StateMsg,
    TelemetryMsg,
)
from rabic_contract.robot import RobotMeta, RobotState

DOF = 7
FR3_TAU_MAX = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)


def sample_state(dof: int = DOF, seed: int = 0) -> RobotState:
    rng = np.random.default_rng(seed)
    pose = np.eye(4)
    pose[:3, 3] = [0.3, -0.1, 0.5]
    return RobotState(
        dof=dof,
        tick=1234,
        time_s=1.234,
        q_rad=rng.uniform(-2, 2, dof),
        dq_rad_per_s=rng.uniform(-1, 1, dof),
        tau_cmd_Nm=rng.uniform(-10, 10, dof),
        tau_measured_Nm=rng.uniform(-50, 50, dof),
        tau_ext_Nm=rng.uniform(-5, 5, dof),
        pose_ee=pose.reshape(-1, order="F"),
        contact_force_N=3.5,
        mode="move",
        reflex=False,
        torque_limited=True,
        success_rate=0.97,
    )


def sample_meta(dof: int = DOF) -> RobotMeta:
    return RobotMeta(
        robot_id="fr3",
        model="fr3",
        joint_names=tuple(f"fr3_joint{i + 1}" for i in range(dof)),
        tau_max_Nm=(FR3_TAU_MAX * 2)[:dof],
        tau_rate_max_Nm_per_s=(1000.0,) * dof,
        q_min_rad=(-2.9,) * dof,
        q_max_rad=(2.9,) * dof,
        dq_max_rad_per_s=(2.62,) * dof,
        period_ns=1_000_000,
        gravity_compensated=True,
        model_hash="0123456789abcdef",
        scene="A.1",
    )


def sample_messages(dof: int = DOF) -> dict[str, object]:
    """One valid message object per kind (telemetry: the RABIC variant)."""
    rng = np.random.default_rng(1)
    n_terms = 3
    summary = LatencySummary(
        count=100, p50_us=230.0, p90_us=400.0, p99_us=800.0, p999_us=1200.0, max_us=1500.0
    )
    return {
        "state": StateMsg(robot_id="fr3", seq=41, t_send_ns=10**12, state=sample_state(dof)),
        "command": CommandMsg(
            controller_id="ctl-1",
            seq=40,
            t_send_ns=10**12 + 5,
            state_seq=41,
            tau_Nm=rng.uniform(-5, 5, dof),
        ),
        "telemetry": TelemetryMsg(
            controller_id="ctl-1",
            seq=3,
            t_send_ns=10**12 + 7,
            controller="rabic",
            params_name="B.1",
            tick=1234,
            time_s=1.234,
            theta_d_rad=rng.normal(size=dof),
            e_rad=rng.normal(size=dof),
            tau_Nm=rng.normal(size=dof),
            theta_r_rad=rng.normal(size=dof),
            xi1=rng.normal(size=dof),
            xi2=rng.normal(size=dof),
            z=rng.normal(size=dof),
            phi_hat=rng.normal(size=(dof, n_terms)),
            psi_hat=rng.uniform(0, 1, dof),
        ),
        "health": HealthMsg(
            robot_id="fr3",
            seq=9,
            t_send_ns=10**12 + 9,
            tick=1234,
            cycles=1234,
            misses=12,
            stale=3,
            rejected={"dof": 2, "lease": 1},
            consecutive_misses=0,
            consecutive_misses_max=4,
            success_rate=0.99,
            success_rate_min=0.93,
            rtt_us=summary,
            jitter_us=summary,
            reflex=False,
            reflex_reason="",
            mode="move",
            lease_holder="ctl-1",
            success_rate_min_recent=0.96,
            consecutive_misses_max_recent=2,
        ),
        "control": ControlMsg(
            sender_id="op", seq=1, t_send_ns=10**12 + 11, verb="switch_controller", arg="pd"
        ),
        "control_reply": ControlReply(
            responder_id="fr3",
            seq=2,
            t_send_ns=10**12 + 13,
            request_seq=1,
            verb="claim",
            ok=False,
            reason="lease_held",
            lease_holder="ctl-1",
        ),
        "meta": MetaMsg(seq=0, t_send_ns=10**12 + 17, meta=sample_meta(dof)),
    }


@dataclass(frozen=True)
class Codec:
    """How to encode and decode one kind, and its field table."""

    encode: Callable[[Any], bytes]
    decode: Callable[[bytes], Any]
    # field name -> category: uint, float, bool, str, bin, map, strlist
    fields: dict[str, str]
    arrays: dict[str, int]  # array field -> number of float64 values in the sample


_HEADER = {"v": "uint", "kind": "str", "seq": "uint", "t_send_ns": "uint"}


def codecs(dof: int = DOF) -> dict[str, Codec]:
    n_terms = 3
    return {
        "state": Codec(
            codec.encode_state,
            lambda b: codec.decode_state(b, dof),
            {
                **_HEADER,
                "robot_id": "str",
                "tick": "uint",
                "time_s": "float",
                "q_rad": "bin",
                "dq_rad_per_s": "bin",
                "tau_cmd_Nm": "bin",
                "tau_measured_Nm": "bin",
                "tau_ext_Nm": "bin",
                "pose_ee": "bin",
                "contact_force_N": "float",
                "mode": "str",
                "reflex": "bool",
                "torque_limited": "bool",
                "success_rate": "float",
            },
            {k: dof for k in ("q_rad", "dq_rad_per_s", "tau_cmd_Nm", "tau_measured_Nm", "tau_ext_Nm")}
            | {"pose_ee": 16},
        ),
        "command": Codec(
            codec.encode_command,
            lambda b: codec.decode_command(b, dof),
            {**_HEADER, "controller_id": "str", "state_seq": "uint", "tau_Nm": "bin"},
            {"tau_Nm": dof},
        ),
        "telemetry": Codec(
            codec.encode_telemetry,
            lambda b: codec.decode_telemetry(b, dof),
            {
                **_HEADER,
                "controller_id": "str",
                "controller": "str",
                "params": "str",
                "tick": "uint",
                "time_s": "float",
                "n_terms": "uint",
                **{k: "bin" for k in ("theta_d_rad", "e_rad", "tau_Nm", "theta_r_rad", "xi1", "xi2", "z")},
                "phi_hat": "bin",
                "psi_hat": "bin",
            },
            {
                k: dof
                for k in (
                    "theta_d_rad",
                    "e_rad",
                    "tau_Nm",
                    "theta_r_rad",
                    "xi1",
                    "xi2",
                    "z",
                    "psi_hat",
                )
            }
            | {"phi_hat": dof * n_terms},
        ),
        "health": Codec(
            codec.encode_health,
            codec.decode_health,
            {
                **_HEADER,
                "robot_id": "str",
                **{k: "uint" for k in ("tick", "cycles", "misses", "stale")},
                "rejected": "map",
                "consecutive_misses": "uint",
                "consecutive_misses_max": "uint",
                "success_rate": "float",
                "success_rate_min": "float",
                "success_rate_min_recent": "float",
                "consecutive_misses_max_recent": "uint",
                "rtt_us": "map",
                "jitter_us": "map",
                "reflex": "bool",
                "reflex_reason": "str",
                "mode": "str",
                "lease_holder": "str",
            },
            {},
        ),
        "control": Codec(
            codec.encode_control,
            codec.decode_control,
            {**_HEADER, "sender_id": "str", "verb": "str", "arg": "str"},
            {},
        ),
        "control_reply": Codec(
            codec.encode_control_reply,
            codec.decode_control_reply,
            {
                **_HEADER,
                "responder_id": "str",
                "request_seq": "uint",
                "verb": "str",
                "ok": "bool",
                "reason": "str",
                "lease_holder": "str",
            },
            {},
        ),
        "meta": Codec(
            codec.encode_meta,
            codec.decode_meta,
            {
                **_HEADER,
                "robot_id": "str",
                "model": "str",
                "dof": "uint",
                "joint_names": "strlist",
                **{
                    k: "bin"
                    for k in (
                        "tau_max_Nm",
                        "tau_rate_max_Nm_per_s",
                        "q_min_rad",
                        "q_max_rad",
                        "dq_max_rad_per_s",
                    )
                },
                "period_ns": "uint",
                "gravity_compensated": "bool",
                "model_hash": "str",
                "scene": "str",
            },
            {
                k: dof
                for k in (
                    "tau_max_Nm",
                    "tau_rate_max_Nm_per_s",
                    "q_min_rad",
                    "q_max_rad",
                    "dq_max_rad_per_s",
                )
            },
        ),
    }


OPTIONAL_FIELDS = {"control": {"arg"}, "health": {"success_rate_min_recent", "consecutive_misses_max_recent"}}
"""Fields a decoder accepts absent (besides the PD-only telemetry case)."""

KINDS = tuple(codecs())


def valid_map(kind: str, dof: int = DOF) -> dict[str, Any]:
    """The sample message of ``kind`` as a plain msgpack map, ready to be tampered with."""
    raw = codecs(dof)[kind].encode(sample_messages(dof)[kind])
    decoded: dict[str, Any] = msgpack.unpackb(raw)
    return decoded


def pack(m: object) -> bytes:
    out: bytes = msgpack.packb(m)
    return out


def free_tcp_port() -> int:
    """A TCP port on loopback that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
    return port
