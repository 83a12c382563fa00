"""The client side of a robot's Zenoh interface: what any tool (the controller, the
dashboard, a test, a script) needs to talk to a robot.

:func:`fetch_meta` queries the robot's ``meta`` (schema checked); :func:`control_request`
sends a control verb (e-stop, recover, lease claim/release, restart, switch controller) as
a query to every queryable on the robot's control key and returns the decoded replies.
"""

from __future__ import annotations

import time

import zenoh

from rabic_contract.codec import decode_control_reply, decode_meta, encode_control
from rabic_contract.errors import DecodeError, RobotUnavailable, SchemaMismatch
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import SCHEMA_VERSION, ControlMsg, ControlReply
from rabic_contract.robot import RobotMeta


def fetch_meta(session: zenoh.Session, robot_id: str, timeout_s: float) -> RobotMeta:
    """Query the robot's ``meta``; retry until ``timeout_s``.

    Raises:
        SchemaMismatch: the robot speaks another schema version.
        RobotUnavailable: no robot answered in time.
    """
    keys = RobotKeys.for_robot(robot_id)
    deadline = time.monotonic() + timeout_s
    while True:
        for reply in session.get(keys.meta, timeout=1.0):
            if reply.ok is None:
                continue
            try:
                return decode_meta(reply.ok.payload.to_bytes()).meta
            except DecodeError as exc:
                if exc.reason == "version":
                    raise SchemaMismatch(
                        f"robot {robot_id!r} speaks another schema version ({exc}); this "
                        f"client speaks version {SCHEMA_VERSION}"
                    ) from None
                raise SchemaMismatch(f"robot {robot_id!r} sent an invalid meta: {exc}") from None
        if time.monotonic() > deadline:
            raise RobotUnavailable(
                f"no robot {robot_id!r} answered on {keys.meta} within {timeout_s:.0f} s "
                "(is the emulator or bridge running, and on the same zenoh network?)"
            )
        time.sleep(0.1)


def control_request(
    session: zenoh.Session,
    robot_id: str,
    sender: str,
    verb: str,
    arg: str = "",
    timeout_s: float = 2.0,
    *,
    remote_only: bool = False,
) -> list[ControlReply]:
    """Send a control verb as a query; return the replies (robot and/or controller).
    ``remote_only``: not to this session's own queryables (a controller claiming)."""
    keys = RobotKeys.for_robot(robot_id)
    msg = ControlMsg(
        sender_id=sender,
        seq=int(time.monotonic_ns() & 0xFFFFFFFF),
        t_send_ns=time.monotonic_ns(),
        verb=verb,
        arg=arg,
    )
    replies = []
    for reply in session.get(
        keys.control,
        payload=encode_control(msg),
        timeout=timeout_s,
        target=zenoh.QueryTarget.ALL,  # robot and controller both serve the control key
        consolidation=zenoh.ConsolidationMode.NONE,
        allowed_destination=zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY,
    ):
        if reply.ok is not None:
            try:
                replies.append(decode_control_reply(reply.ok.payload.to_bytes()))
            except DecodeError:
                continue
    return replies
