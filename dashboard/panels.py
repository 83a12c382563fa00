"""The viser GUI: live plots, health, torque, controls.

All handles are updated from the dashboard's update thread only; viser batches the
messages to the browsers. A plot gets new data only when its source has new rows, so an
idle (or silent) stream costs nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import viser.uplot

from dashboard.buffers import SeriesBuffer
from dashboard.feed import RobotFeed
from dashboard.html import (
    PALETTE,
    ROBOT_TIME_LABEL,
    adaptive_table_html,
    health_html,
    joint_labels,
    note_html,
    status_html,
    torque_bars_html,
)
from dashboard.status import LinkState, assess_health
from rabic_contract.messages import (
    CONTROLLER_PD,
    CONTROLLER_RABIC,
    VERB_ESTOP,
    VERB_RECOVER,
    VERB_RESTART_SCENARIO,
    VERB_SWITCH_CONTROLLER,
)

Send = Callable[[str, str, "viser.ClientHandle | None"], None]
"""Sends a control verb (verb, arg, the client that asked)."""

PLOT_HEIGHT_PX = 170


DEFAULT_WINDOW_S = 10.0
"""The charts' time window until a user chooses another [s]."""


_TINY = float(np.finfo(np.float64).tiny)  # the smallest normal float64


class TimePlot:
    """One uPlot time series chart: x = seconds before the chart's newest row, on a fixed
    range ``[-window, 0]``; one series per column.

    Why relative time on a fixed range, not robot time: viser's chart (1.1) keeps an
    auto-scaled x range *relative to the data's span* across pushes, and rewrites that
    relation from the chart's scale at each push. In three 30-minute soaks (2026-12-24
    00:01, e and h) charts went blank for good, each with a scale 0.8–1.2 s wide lying
    before its data (in h, all ten from the first half minute: data 32.1–42.1 s, scale
    29.3–30.5 s; in the others some, near the end). How the relation went wrong is not
    traced (a push applied against a scale one push old would do it, and each time the
    browser was busy). A fixed x range is not auto-scaled, so viser never rewrites it:
    the chart shows ``[-window, 0]`` whatever the pushes, and a user's zoom still holds
    (double-click resets it).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        title: str,
        labels: Sequence[str],
        *,
        scale: float = 1.0,
        y_range: tuple[float, float] | None = None,
        height: int = PLOT_HEIGHT_PX,
        window_s: float = DEFAULT_WINDOW_S,
    ) -> None:
        """Add the chart.

        Args:
            gui: where to add it.
            title: chart title.
            labels: series labels.
            scale: factor applied to the values (e.g. 1000 for rad → mrad).
            y_range: fixed y range; None: auto.
            height: chart height [px].
            window_s: the x range's width [s] (:meth:`update` changes it).
        """
        self.title = title
        self.scale = scale
        self._y_range = y_range
        self._window_s = window_s
        self._last_t = math.nan
        self._len = 0
        series: list[viser.uplot.Series] = [{"label": "s before newest"}]
        for i, label in enumerate(labels):
            series.append({"label": label, "stroke": PALETTE[i % len(PALETTE)], "width": 1.25})
        # the robot time of each row, not drawn (its own scale, hidden): the legend shows it
        # under the cursor, and a reader of the page sees the chart advance in it
        series.append({"label": ROBOT_TIME_LABEL, "show": False, "scale": "robot_time"})
        empty = np.zeros(0)
        self.handle = gui.add_uplot(
            data=(empty, *(empty for _ in labels), empty),
            series=tuple(series),
            title=title,
            scales=self._scales(),
            height=height,
        )

    def _scales(self) -> dict[str, viser.uplot.Scale]:
        scales: dict[str, viser.uplot.Scale] = {"x": {"time": False, "range": (-self._window_s, 0.0)}}
        if self._y_range is not None:
            scales["y"] = {"range": self._y_range}
        return scales

    def update(self, t: np.ndarray, values: np.ndarray, window_s: float | None = None) -> bool:
        """Show rows ``values`` (shape (k, n)) at robot times ``t`` [s] (shape (k,)), against
        the newest; no-op if unchanged. ``window_s``: the window they were taken from
        (a new one changes the x range: viser then builds the chart anew).

        Returns:
            Whether new data was sent.
        """
        if window_s is not None and window_s != self._window_s:
            self._window_s = window_s
            self.handle.scales = self._scales()
        k = int(t.shape[0])
        last = float(t[-1]) if k else math.nan
        if k == self._len and (last == self._last_t or (k == 0 and self._len == 0)):
            return False
        if k == 0:
            # Cleared as one row of NaN, never as empty arrays (an empty push made viser's
            # auto-scaled range NaN for good; with the fixed range it is only kept tidy).
            x, t = np.zeros(1), np.full(1, math.nan)
            values = np.full((1, values.shape[1]), math.nan)
        else:
            x = t - last
        self._len, self._last_t = k, last
        y = values * self.scale if self.scale != 1.0 else values
        # Subnormals sent as 0: uPlot's auto y range of a window holding only values like
        # ±1e-323 is NaN (its tick step, 10^floor(log10 span), underflows to 0), and the
        # chart then draws nothing (soak n's tau_ext, a decay stuck at subnormals).
        y = np.where(np.abs(y) < _TINY, 0.0, y)
        columns = (np.ascontiguousarray(y[:, j]) for j in range(y.shape[1]))
        self.handle.data = (x, *columns, np.ascontiguousarray(t, dtype=np.float64))
        return True

    def remove(self) -> None:
        """Remove the chart."""
        self.handle.remove()


def _plot_from(
    plot: TimePlot,
    buf: SeriesBuffer | None,
    channel: str,
    window_s: float,
    points: int,
    cols: slice | None = None,
) -> None:
    if buf is None:
        return
    snap = buf.snapshot(window_s, points, (channel,))
    values = snap.channels[channel]
    plot.update(snap.t, values if cols is None else values[:, cols], window_s)


@dataclass
class BannerSet:
    """The status banner, repeated on top of each panel."""

    handles: list[viser.GuiHtmlHandle]
    _last: str = ""

    def show(self, html: str) -> None:
        """Show ``html`` in every copy (only when it changed)."""
        if html != self._last:
            self._last = html
            for h in self.handles:
                h.content = html


class ControlPanel:
    """E-stop (immediate), recover / switch controller / restart scenario (confirmed)."""

    def __init__(self, gui: viser.GuiApi, send: Send) -> None:
        self._send = send
        estop = gui.add_button("E-STOP", color="red", icon=viser.Icon.HAND_STOP, hint="safe stop now")
        estop.on_click(lambda event: self._send(VERB_ESTOP, "", event.client))
        recover = gui.add_button("Recover", color="green", icon=viser.Icon.REFRESH)
        recover.on_click(
            lambda event: self._confirm(
                event.client,
                "Recover the robot?",
                "Clears the reflex or e-stop; the robot returns to idle and the lease holder "
                "drives it again.",
                "Recover now",
                VERB_RECOVER,
                "",
            )
        )
        self.controller = gui.add_button_group("Controller", options=("RABIC", "PD"))
        self.controller.on_click(self._on_switch)
        restart = gui.add_button("Restart scenario", icon=viser.Icon.PLAYER_SKIP_BACK)
        restart.on_click(
            lambda event: self._confirm(
                event.client,
                "Restart the scenario?",
                "Resets the robot's scene and time to 0; the controller restarts with it.",
                "Restart now",
                VERB_RESTART_SCENARIO,
                "",
            )
        )

    def _on_switch(self, event: viser.GuiEvent[Any]) -> None:
        label = str(event.target.value)
        kind = CONTROLLER_PD if label == "PD" else CONTROLLER_RABIC
        self._confirm(
            event.client,
            f"Switch the controller to {label}?",
            "The controller switches its control law at the next state and resets its "
            "integrators and estimates.",
            f"Switch to {label}",
            VERB_SWITCH_CONTROLLER,
            kind,
        )

    def _confirm(
        self, client: viser.ClientHandle | None, title: str, text: str, ok_label: str, verb: str, arg: str
    ) -> None:
        if client is None:
            return
        with client.gui.add_modal(title) as modal:
            client.gui.add_markdown(text)
            ok = client.gui.add_button(ok_label, color="blue")
            cancel = client.gui.add_button("Cancel", color="gray")

            def on_ok(_: viser.GuiEvent[Any]) -> None:
                modal.close()
                self._send(verb, arg, client)

            ok.on_click(on_ok)
            cancel.on_click(lambda _: modal.close())


class HealthPanel:
    """The deadline-health table and a round-trip plot."""

    def __init__(self, gui: viser.GuiApi) -> None:
        self.html = gui.add_html(health_html([], stale=False))
        self.rtt = TimePlot(gui, "round trip [µs]", ("p50", "p99"), height=140)
        self._last = ""

    def update(self, feed: RobotFeed, robot_live: bool, window_s: float, points: int) -> None:
        """Refresh from the feed's latest health message and history."""
        h = feed.latest_health
        if h is None:
            html = health_html([], stale=not robot_live)
        else:
            figures = assess_health(h, feed.miss_window.rate(), feed.meta.period_ns)
            html = health_html(figures, stale=not robot_live)
        if html != self._last:
            self._last = html
            self.html.content = html
        _plot_from(self.rtt, feed.health, "rtt", window_s, points)


class RobotPanels:
    """The per-robot tabs: tracking error, adaptive parameters, torques."""

    def __init__(self, server: viser.ViserServer, feed: RobotFeed) -> None:
        self.server = server
        self.feed = feed
        meta = feed.meta
        self.labels = joint_labels(meta.joint_names)
        self.tau_max = np.array(meta.tau_max_Nm)
        gui = server.gui
        # One scrolling panel of folders, not tabs: a chart created in a hidden tab has zero
        # width, and viser's x-range logic then keeps the range of its first data for good.
        self.panel = gui.add_panel()
        self.banners: list[viser.GuiHtmlHandle] = []
        with self.panel.add_tab("Live", viser.Icon.CHART_LINE):
            self.banners.append(gui.add_html(""))
            with gui.add_folder("Tracking error"):
                self.e_r = TimePlot(gui, "θr − θ [mrad]", self.labels, scale=1e3, height=200)
                self.e_d = TimePlot(gui, "θd − θ [mrad]", self.labels, scale=1e3, height=200)
            with gui.add_folder("Torque and contact"):
                self.bars = gui.add_html("")
                self.tau_pct = TimePlot(gui, "commanded τ / τmax [%]", self.labels, y_range=(-110.0, 110.0))
                self.tau_ext = TimePlot(gui, "external torque τ_ext [Nm]", self.labels)
                self.contact = TimePlot(gui, "contact force [N]", ("|F|",), height=140)
            self.adaptive_folder = gui.add_folder("Adaptive parameters")
            with self.adaptive_folder:
                self.adaptive_note = gui.add_html(note_html("waiting for RABIC telemetry…"))
                self.adaptive_table = gui.add_html("")
        self.phi: list[TimePlot] = []
        self.psi: TimePlot | None = None
        self._phi_width = 0
        self.panel.dock_left()
        self.panel.set_width(560)
        self._bars_last = ""
        self._adaptive_last = ""

    def _ensure_adaptive(self, n_terms: int) -> None:
        if n_terms == self._phi_width:
            return
        for p in self.phi:
            p.remove()
        if self.psi is not None:
            self.psi.remove()
        gui = self.server.gui
        with self.adaptive_folder:
            self.phi = [
                TimePlot(gui, f"φ̂ Taylor term {k} (per joint)", self.labels, height=150)
                for k in range(n_terms)
            ]
            self.psi = TimePlot(gui, "ψ̂ robust bound (per joint)", self.labels, height=150)
        self._phi_width = n_terms

    def update_tracking(self, window_s: float, points: int) -> None:
        """Refresh the tracking-error charts (only charts with new rows send data)."""
        feed = self.feed
        _plot_from(self.e_r, feed.telemetry, "e_r", window_s, points)
        _plot_from(self.e_d, feed.telemetry, "e_d", window_s, points)

    def update_torque(self, window_s: float, points: int) -> None:
        """Refresh the torque charts and the torque-against-limit bars."""
        feed = self.feed
        snap = feed.telemetry.snapshot(window_s, points, ("tau",))
        self.tau_pct.update(snap.t, 100.0 * snap.channels["tau"] / self.tau_max, window_s)
        _plot_from(self.tau_ext, feed.state, "tau_ext", window_s, points)
        _plot_from(self.contact, feed.state, "contact", window_s, points)
        tel = feed.latest_telemetry
        st = feed.latest_state
        if tel is not None:
            html = torque_bars_html(
                self.labels,
                np.asarray(tel.tau_Nm),
                self.tau_max,
                bool(st is not None and st.state.torque_limited),
            )
            if html != self._bars_last:
                self._bars_last = html
                self.bars.content = html

    def update_adaptive(self, window_s: float, points: int) -> None:
        """Refresh the adaptive-parameter charts and table."""
        self._update_adaptive(window_s, points)

    def _update_adaptive(self, window_s: float, points: int) -> None:
        feed = self.feed
        tel = feed.latest_telemetry
        buf = feed.adaptive
        dof = feed.meta.dof
        if tel is not None and tel.controller == CONTROLLER_PD:
            note = note_html("PD controller: no adaptive parameters (plots show the last RABIC run, if any)")
        elif buf is None:
            note = note_html("waiting for RABIC telemetry…")
        else:
            note = note_html(f"φ̂: {buf.widths['phi'] // dof} Taylor terms per joint; ψ̂: one per joint")
        if note != self._adaptive_last:
            self._adaptive_last = note
            self.adaptive_note.content = note
        if buf is None:
            return
        n_terms = buf.widths["phi"] // dof
        self._ensure_adaptive(n_terms)
        snap = buf.snapshot(window_s, points)
        phi = snap.channels["phi"].reshape(-1, dof, n_terms)
        for k, plot in enumerate(self.phi):
            plot.update(snap.t, phi[:, :, k], window_s)
        if self.psi is not None:
            self.psi.update(snap.t, snap.channels["psi"], window_s)
        if tel is not None and tel.phi_hat is not None and tel.psi_hat is not None:
            self.adaptive_table.content = adaptive_table_html(
                self.labels, np.asarray(tel.phi_hat), np.asarray(tel.psi_hat)
            )

    def remove(self) -> None:
        """Remove the panel and everything in it."""
        self.panel.remove()


def banner_html(robot_id: str | None, link: LinkState | None, feed: RobotFeed | None, note: str) -> str:
    """The status banner for the current robot."""
    controller = ""
    if feed is not None and feed.latest_telemetry is not None:
        t = feed.latest_telemetry
        controller = f"controller {t.controller_id} ({t.controller.upper()}, {t.params_name})"
    return status_html(robot_id, link, controller, note)
