"""The dashboard process: a viser server, robot discovery, and one update loop.

Threads: Zenoh's own threads fill the feed's rings; one update loop (this module) drains
them at ``scene_hz`` (20 Hz), poses the 3D robot and refreshes the plots, health and
banners in turn (see :meth:`DashboardApp.step`); viser sends the result to the browsers
from its event-loop thread and runs button callbacks in its thread pool (control requests
are Zenoh queries, answered in milliseconds).

The GUI is shared by every browser (viser keeps it on the server), so the robot selector
and the time window are the same for all viewers; confirmation dialogs are per browser.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
import threading
import time

import viser
import zenoh

from dashboard.config import TIME_WINDOWS_S, DashboardConfig
from dashboard.feed import Discovery, RobotFeed
from dashboard.html import note_html, status_html
from dashboard.panels import DEFAULT_WINDOW_S, BannerSet, ControlPanel, HealthPanel, RobotPanels, banner_html
from dashboard.scene3d import SceneUnavailable, scene_for_meta
from dashboard.status import LIVE, LinkState, link_state
from dashboard.view3d import SceneView
from rabic_contract.client import control_request
from rabic_contract.proc import run_until_signal
from rabic_contract.ratelog import RateLimitedLog
from rabic_contract.robot import RobotMeta
from rabic_contract.zenoh_config import open_session

log = logging.getLogger("rabic.dashboard")

NO_ROBOT = "(searching…)"


def _window_label(seconds: float) -> str:
    return f"{seconds:g} s"


class RobotView:
    """Everything shown for one robot: its feed, its tabs and its 3D scene."""

    def __init__(
        self, server: viser.ViserServer, session: zenoh.Session, meta: RobotMeta, cfg: DashboardConfig
    ):
        self.meta = meta
        self.feed = RobotFeed(session, meta, cfg)
        self.panels = RobotPanels(server, self.feed)
        self.view3d: SceneView | None = None
        try:
            scene = scene_for_meta(meta)
            self.view3d = SceneView(server, scene)
            self.note = f"3D: {scene.label}" + (
                "" if scene.matches_robot else " (rebuilt locally; differs from the robot's model)"
            )
            if meta.model == "wmm":
                self.note += "; base pose from wheel odometry"
        except SceneUnavailable as exc:
            self.note = f"no 3D view: {exc}"
            log.warning("robot %r: %s", meta.robot_id, exc)

    @property
    def robot_id(self) -> str:
        """The robot's id."""
        return self.meta.robot_id

    def close(self) -> None:
        """Unsubscribe and remove the robot's GUI and scene."""
        self.feed.close()
        self.panels.remove()
        if self.view3d is not None:
            self.view3d.remove()


class DashboardApp:
    """The dashboard's state and update loop."""

    def __init__(self, cfg: DashboardConfig, session: zenoh.Session, server: viser.ViserServer) -> None:
        self.cfg = cfg
        self.session = session
        self.server = server
        self.sender_id = f"dashboard@{socket.gethostname()}-{os.getpid()}"
        self._stop = threading.Event()
        self._requested: str | None = cfg.robot_id
        self._options: tuple[str, ...] = ()
        self._last_link: tuple[str, str] | None = None
        self._rlog = RateLimitedLog(log, period_s=10.0)
        self.view: RobotView | None = None
        self.window_s = DEFAULT_WINDOW_S
        self._build_main_panel()
        self.banners = BannerSet([self.banner])
        self.discovery = Discovery(session)

    # ---------------------------------------------------------------- GUI
    def _build_main_panel(self) -> None:
        gui = self.server.gui
        gui.configure_theme(show_logo=False, show_share_button=False, control_width="large")
        self.server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        gui.set_panel_label("rabic-hil dashboard")
        gui.main_panel.dock_right()
        gui.main_panel.set_width(420)
        self.banner = gui.add_html(status_html(None, None, ""))
        self.robot_select = gui.add_dropdown("Robot", options=(NO_ROBOT,), hint="robots found on Zenoh")
        self.robot_select.on_update(self._on_robot_chosen)
        labels = tuple(_window_label(w) for w in TIME_WINDOWS_S)
        self.window_select = gui.add_dropdown(
            "Plot window", options=labels, initial_value=_window_label(DEFAULT_WINDOW_S)
        )
        self.window_select.on_update(self._on_window_chosen)
        with gui.add_folder("Controls"):
            self.controls = ControlPanel(gui, self._send)
        with gui.add_folder("Deadline health"):
            self.health = HealthPanel(gui)
        self.info = gui.add_html("")

    def _on_robot_chosen(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        value = str(event.target.value)
        if value != NO_ROBOT:
            self._requested = value

    def _on_window_chosen(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        try:
            self.window_s = float(str(event.target.value).removesuffix(" s"))
        except ValueError:
            self.window_s = DEFAULT_WINDOW_S

    def _send(self, verb: str, arg: str, client: viser.ClientHandle | None) -> None:
        view = self.view
        if view is None:
            if client is not None:
                client.add_notification(verb, "no robot selected", auto_close_seconds=4.0, color="red")
            return
        robot = view.robot_id
        try:
            replies = control_request(self.session, robot, self.sender_id, verb, arg, timeout_s=1.0)
        except zenoh.ZError as exc:
            replies = []
            log.error("control %s %s to %r failed: %s", verb, arg, robot, exc)
        ok = bool(replies) and all(r.ok for r in replies)
        body = ", ".join(f"{r.responder_id}: {'ok' if r.ok else r.reason}" for r in replies) or (
            "no reply: is the robot (or, for a controller switch, the controller) running?"
        )
        log.info(
            "control %s%s to %r from %s: %s", verb, f" {arg}" if arg else "", robot, self.sender_id, body
        )
        if client is not None:
            client.add_notification(
                f"{verb} {arg}".strip(), body, auto_close_seconds=4.0, color="green" if ok else "red"
            )

    # ---------------------------------------------------------------- robots
    def _refresh_options(self, robots: list[str], current: str | None) -> None:
        options = tuple(robots) if robots else (NO_ROBOT,)
        if options != self._options:
            self._options = options
            self.robot_select.options = options
        value = current if current in options else options[0]
        if self.robot_select.value != value:
            self.robot_select.value = value  # type: ignore[misc]  # settable; viser types it read-only

    def _select(self) -> None:
        robots = self.discovery.robots()
        target = self._requested
        if target is None:
            target = self.view.robot_id if self.view is not None else (robots[0] if robots else None)
        if target is not None and target not in robots:
            robots = [*robots, target]  # asked for on the command line, not seen yet
        self._refresh_options(robots, target)
        if target is None:
            return
        meta = self.discovery.meta(target)
        view = self.view
        if meta is None or (view is not None and view.robot_id == target and view.meta == meta):
            return
        if view is not None:
            view.close()
            self.view = None
        log.info("showing robot %r (%s, scene %s, %d joints)", target, meta.model, meta.scene, meta.dof)
        self.view = RobotView(self.server, self.session, meta, self.cfg)
        self.banners = BannerSet([self.banner, *self.view.panels.banners])
        self.info.content = note_html(self.view.note)

    # ---------------------------------------------------------------- loop
    def link(self) -> LinkState | None:
        """The link state of the robot shown (None: none)."""
        view = self.view
        if view is None:
            return None
        rx = view.feed.last_rx_ns
        return link_state(
            time.monotonic_ns(),
            rx["state"],
            rx["health"],
            rx["telemetry"],
            self.discovery.alive(view.robot_id),
            self.cfg.stale_after_s,
        )

    def step(self, k: int) -> None:
        """Round ``k`` of the update loop.

        Every round: robot selection, the messages that arrived, the 3D pose. Then, in a
        cycle of four rounds: the banner and the tracking-error charts every other round
        (half the loop rate: 10 Hz), the torque panel and the health panel with the
        adaptive charts once each (a quarter: 5 Hz; estimates and percentiles move slowly).
        """
        self._select()
        view = self.view
        if view is not None:
            view.feed.drain()
            latest = view.feed.latest_state
            if view.view3d is not None and latest is not None:
                view.view3d.update(latest.state.q_rad, latest.state.tick)
        link = self.link()
        self._log_transitions(link)
        points = self.cfg.plot_points
        phase = k % 4
        if phase in (0, 2):
            robot_id = view.robot_id if view is not None else self._requested
            self.banners.show(banner_html(robot_id, link, view.feed if view else None, ""))
        if view is None or link is None:
            return
        panels = view.panels
        if phase in (0, 2):
            panels.update_tracking(self.window_s, points)
        elif phase == 1:
            panels.update_torque(self.window_s, points)
        else:
            self.health.update(view.feed, link.robot == LIVE, self.window_s, points)
            panels.update_adaptive(self.window_s, points)

    def _log_transitions(self, link: LinkState | None) -> None:
        state = None if link is None else (link.robot, link.controller)
        if state != self._last_link and link is not None and self.view is not None:
            log.info("robot %r: %s, controller: %s", self.view.robot_id, link.robot, link.controller)
        self._last_link = state

    def run(self) -> None:
        """The update loop, until :meth:`stop`."""
        period = 1.0 / self.cfg.scene_hz
        k = 0
        next_t = time.monotonic()
        while not self._stop.wait(max(0.0, next_t - time.monotonic())):
            next_t += period
            now = time.monotonic()
            if next_t < now:  # fell behind: skip, do not burst
                next_t = now + period
            try:
                with self.server.atomic():  # one message window (and one wake-up) per round
                    self.step(k)
            except Exception as exc:  # keep serving: a bad frame must not kill the page
                self._rlog.warning("step", "dashboard update failed: %r", exc)
                log.debug("update failure", exc_info=True)
            k += 1

    def stop(self) -> None:
        """End :meth:`run` (from a signal handler or another thread)."""
        self._stop.set()

    def close(self) -> None:
        """Unsubscribe everything (the session and server stay open; their owner closes them)."""
        self.discovery.close()
        if self.view is not None:
            self.view.feed.close()
            self.view = None


def run(cfg: DashboardConfig) -> int:
    """Serve the dashboard until SIGINT/SIGTERM."""
    logging.getLogger("websockets").setLevel(logging.WARNING)  # one line per browser otherwise
    with open_session(cfg.zenoh) as session:
        server = viser.ViserServer(host=cfg.host, port=cfg.port, label="rabic-hil", verbose=False)
        app: DashboardApp | None = None
        try:
            app = DashboardApp(cfg, session, server)
            port = server.get_port()
            if cfg.port and port != cfg.port:  # viser moves on silently when a port is taken
                log.warning("port %d is taken: the dashboard listens on %d instead", cfg.port, port)
            # One write: a line split by a log line from another thread is not parseable.
            sys.stdout.write(f"dashboard listening on http://{cfg.host}:{port}\n")
            sys.stdout.flush()
            log.info("dashboard on http://%s:%d (zenoh session %s)", cfg.host, port, session.zid())
            run_until_signal(app.run, app.stop, name="dashboard")
        finally:
            if app is not None:
                app.close()
            server.stop()
    return 0
