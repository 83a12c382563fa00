"""The dashboard in a real browser, against a real emulator + controller + dashboard.

Each test starts its own processes on free ports (a fresh dashboard each time: viser keeps
GUI state on the server) and a fresh browser context. The page is inspected through
viser's end-to-end hooks (``window.__viserSceneTree``, ``__viserTestpoints``,
``__viserMutable``) and the ``data-*`` attributes of the dashboard's HTML.
"""

from __future__ import annotations

import datetime
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import zenoh
from playwright.sync_api import Page

from dashboard.headless import last_page_memory, page_memory_line, page_plots_line, plots_at_end
from dashboard.html import ROBOT_TIME_LABEL
from rabic_contract.codec import decode_state, decode_telemetry
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import TelemetryMsg
from rabic_contract.robot import MODE_ESTOP, MODE_IDLE, MODE_MOVE
from rabic_scenarios.factories import make_backend
from tests.browser.conftest import Stack, artifacts_dir, free_port, long_tasks, wait_for
from tests.integration.conftest import Collector

pytestmark = [pytest.mark.browser, pytest.mark.integration]

PAGE_TIMEOUT_S = 30.0

_CHART_JS = """(prefix) => {
  const ups = Object.values((window.__viserTestpoints || {}).uplots || {});
  for (const u of ups) {
    const el = u.chart.root.querySelector('.u-title');
    const title = el ? el.textContent : '';
    if (title.startsWith(prefix)) return {title, data: u.chart.data.map((a) => Array.from(a)),
                                           series: u.chart.series.map((s) => s.label),
                                           scale_x: [u.chart.scales.x.min, u.chart.scales.x.max]};
  }
  return null;
}"""


def open_dashboard(page: Page, url: str) -> None:
    """Load the page and wait until viser's client is up and has rendered a 3D frame.

    The first frames compile the shaders in SwiftShader, which blocks the page for
    seconds on a loaded machine: interacting before that only makes clicks time out.
    """
    page.goto(url)
    page.wait_for_function(
        "() => window.__viserSceneTree !== undefined && document.querySelector('canvas') !== null"
        " && window.__viserTestpoints !== undefined"
        " && window.__viserTestpoints.rendererInfo.render.frame > 0"
        " && document.querySelector('.rabic-status') !== null",
        timeout=PAGE_TIMEOUT_S * 1e3,
        polling=200,
    )


def wait_responsive(page: Page, timeout_s: float = 60.0) -> None:
    """Wait until the page answers three evaluations in a row within 0.5 s each.

    Timing assertions are about the dashboard, not about a page still busy with its
    start-up (software WebGL compiles its shaders on the page's main thread).
    """
    deadline = time.monotonic() + timeout_s
    fast = 0
    while fast < 3:
        t0 = time.monotonic()
        page.evaluate("() => 1")
        fast = fast + 1 if time.monotonic() - t0 < 0.5 else 0
        if time.monotonic() > deadline:
            raise AssertionError(f"the page stayed busy for {timeout_s:.0f} s: {long_tasks(page)}")
        time.sleep(0.05)


def wait_attached(page: Page, selector: str, timeout_s: float) -> None:
    """Wait until an element matching ``selector`` is in the document.

    One in-page query per poll: the health table and the banner are re-rendered every
    refresh, and ``wait_for_selector`` can resolve an element that is replaced before its
    handle is returned, then time out with the element visible (CI, stop 23).
    """
    page.wait_for_function(
        "(sel) => document.querySelector(sel) !== null", arg=selector, timeout=timeout_s * 1e3, polling=50
    )


def scene_nodes(page: Page) -> list[str]:
    """Names of the nodes in the page's scene tree."""
    return list(page.evaluate("() => Object.keys(window.__viserSceneTree.getState())"))


def chart(page: Page, title_prefix: str) -> dict[str, Any] | None:
    """The data of the uPlot chart whose title starts with ``title_prefix``."""
    result: dict[str, Any] | None = page.evaluate(_CHART_JS, title_prefix)
    return result


def wait_chart(
    page: Page, title_prefix: str, pred: Callable[[dict[str, Any]], bool], what: str
) -> dict[str, Any]:
    """Poll a chart until ``pred`` holds."""

    def check() -> dict[str, Any] | None:
        c = chart(page, title_prefix)
        return c if c is not None and pred(c) else None

    result: dict[str, Any] = wait_for(check, PAGE_TIMEOUT_S, what, poll_s=0.1)
    return result


def status(page: Page) -> dict[str, str]:
    """The banner's data attributes (robot / controller: live, stale, absent, gone)."""
    attrs: dict[str, str] = page.evaluate(
        """() => { const el = document.querySelector('.rabic-status');
                   return el ? {robot: el.dataset.robot, controller: el.dataset.controller} : {}; }"""
    )
    return attrs


def wait_live(page: Page) -> None:
    """Wait until the banner says both the robot and the controller are live."""
    wait_for(
        lambda: status(page) == {"robot": "live", "controller": "live"},
        PAGE_TIMEOUT_S,
        "the banner to show robot and controller live",
        poll_s=0.1,
    )


def test_page_renders_the_robot_in_3d(
    start_stack: Callable[..., Stack], page: Page, zsession: zenoh.Session
) -> None:
    """The page loads, WebGL renders, every robot geom is in the scene tree and follows q."""
    states = Collector(lambda b: np.array(decode_state(b).state.q_rad))
    sub = zsession.declare_subscriber(RobotKeys.for_robot("fr3").state, states)
    stack = start_stack()
    open_dashboard(page, stack.url)
    backend = make_backend("fr3", "D", 1.766)
    robot_geoms = backend.robot_geom_names()
    backend.close()
    assert len(robot_geoms) >= 8

    def all_geoms() -> bool:
        names = {n.rsplit("/", 1)[-1]: n for n in scene_nodes(page)}
        return all(g in names and names[g].startswith("/robot/") for g in robot_geoms)

    wait_for(all_geoms, PAGE_TIMEOUT_S, f"the robot geoms {robot_geoms} in the scene tree", poll_s=0.1)
    assert page.evaluate("() => !!document.querySelector('canvas').getContext('webgl2')"), "no WebGL2 context"
    render = wait_for(
        lambda: (
            (
                r := page.evaluate(
                    "() => { const r = window.__viserTestpoints.rendererInfo.render; return {...r}; }"
                )
            )["frame"]
            > 0
            and r["triangles"] > 0
            and r
        ),
        PAGE_TIMEOUT_S,
        "a rendered WebGL frame with triangles",
        poll_s=0.1,
    )
    assert render["calls"] > 0

    # Poses follow the state: the page's link-7 pose changes whenever the robot moves.
    pose_js = (
        "() => { const p = window.__viserMutable.nodePoseData['/robot/fr3_link7'];"
        " return p && [...p.position, ...p.wxyz]; }"
    )
    first = wait_for(lambda: page.evaluate(pose_js), PAGE_TIMEOUT_S, "a pose of /robot/fr3_link7")
    n0 = len(states.snapshot())
    time.sleep(1.5)  # let the robot move (the scenario sweeps joint 1)
    second = page.evaluate(pose_js)
    q = np.array(states.snapshot()[n0:])
    moved = q.shape[0] > 1 and float(np.ptp(q, axis=0).max()) > 1e-4
    if moved:
        assert not np.allclose(first, second, atol=1e-6), "the robot moved but its 3D pose did not"
    sub.undeclare()

    shot = artifacts_dir() / "dashboard-fr3.png"
    page.screenshot(path=str(shot))
    assert shot.stat().st_size > 20_000

    # what the soak samples of the page: its JS heap and DOM, printed and parsed back
    memory = last_page_memory("noise\n" + page_memory_line(page) + "\n")
    assert memory is not None
    heap = memory["js_heap_MB"]
    assert heap is not None and 1.0 < heap < 2000.0, memory
    assert int(memory["dom_nodes"] or 0) > 50, memory  # the panels, plots and banner


def _by_time(c: dict[str, Any], msgs: list[TelemetryMsg]) -> dict[int, TelemetryMsg]:
    """The telemetry message of each plotted point of chart ``c``, by the robot time in its
    last, hidden series (checked against x: seconds before the newest point)."""
    x, t = c["data"][0], c["data"][-1]
    assert c["series"][-1] == ROBOT_TIME_LABEL
    assert x == pytest.approx([ti - t[-1] for ti in t], abs=1e-9)
    by_time = {round(m.time_s, 6): m for m in msgs}
    return {i: by_time[round(ti, 6)] for i, ti in enumerate(t) if round(ti, 6) in by_time}


def test_plots_advance_and_match_telemetry(
    start_stack: Callable[..., Stack], page: Page, zsession: zenoh.Session
) -> None:
    """Tracking-error plots advance between two reads; their values are the telemetry's at
    the robot times of their hidden series (x: seconds before the newest, on [-10, 0])."""
    tel = Collector(decode_telemetry)
    sub = zsession.declare_subscriber(RobotKeys.for_robot("fr3").telemetry, tel)
    stack = start_stack()
    open_dashboard(page, stack.url)
    first = wait_chart(page, "θr − θ", lambda c: len(c["data"][0]) >= 10, "θr − θ plot data")
    t_first = first["data"][-1][-1]
    second = wait_chart(page, "θr − θ", lambda c: c["data"][-1][-1] > t_first, "the θr − θ plot to advance")
    assert second["data"][0][-1] == 0.0 and min(second["data"][0]) >= -10.0
    assert second["scale_x"] == [-10.0, 0.0], "the x range is fixed, not fitted to the data"
    e_d = chart(page, "θd − θ")
    assert e_d is not None
    sub.undeclare()
    msgs = tel.snapshot()
    matched = _by_time(second, msgs)
    recent = [i for i in matched if i >= len(second["data"][0]) - 25]
    for i in recent:
        m = matched[i]
        e_r_mrad = [second["data"][1 + j][i] for j in range(m.dof)]
        assert e_r_mrad == pytest.approx(1e3 * np.asarray(m.e_rad), abs=1e-6)
    assert len(recent) >= 10, f"only {len(recent)} of the last plotted points match a telemetry message"
    # θd − θ = θd − θr + e (RABIC), at the same telemetry times.
    checked = 0
    for i, m in _by_time(e_d, msgs).items():
        if i < len(e_d["data"][0]) - 10 or m.theta_r_rad is None:
            continue
        want = 1e3 * (np.asarray(m.theta_d_rad) - np.asarray(m.theta_r_rad) + np.asarray(m.e_rad))
        assert [e_d["data"][1 + j][i] for j in range(m.dof)] == pytest.approx(want, abs=1e-6)
        checked += 1
    assert checked >= 5
    # what the soak checks at the end: every chart on screen draws and advances
    plots = plots_at_end(page_plots_line(page))
    assert plots is not None and plots["shown"] >= 2, plots
    assert plots["live"] == plots["shown"], plots


def _modes_after(states: Collector, t_ns: int) -> list[tuple[str, bool]]:
    return [(mode, reflex) for (rx, mode, reflex) in states.snapshot() if rx > t_ns]


def test_estop_and_recover_from_the_page(
    start_stack: Callable[..., Stack], page: Page, zsession: zenoh.Session
) -> None:
    """E-STOP (immediate) puts the emulator in its safe stop; Recover (confirmed) ends it."""

    def decode(b: bytes) -> tuple[int, str, bool]:
        st = decode_state(b).state
        return time.monotonic_ns(), st.mode, st.reflex

    states = Collector(decode)
    sub = zsession.declare_subscriber(RobotKeys.for_robot("fr3").state, states)
    stack = start_stack()
    open_dashboard(page, stack.url)
    wait_live(page)
    wait_responsive(page)
    t_click = time.monotonic_ns()
    page.get_by_role("button", name="E-STOP").click()
    wait_for(
        lambda: any(mode == MODE_ESTOP for mode, _ in _modes_after(states, t_click)),
        3.0,
        "a state in mode 'estop' after clicking E-STOP",
    )
    wait_attached(page, '.rabic-health tr[data-key="mode"][data-level="bad"]', 15.0)
    page.get_by_role("button", name="Recover", exact=True).click()
    page.get_by_role("button", name="Recover now").wait_for(timeout=15_000)
    assert all(mode == MODE_ESTOP for mode, _ in _modes_after(states, time.monotonic_ns() - 200_000_000)), (
        "Recover must wait for its confirmation"
    )
    t_confirm = time.monotonic_ns()
    page.get_by_role("button", name="Recover now").click()
    wait_for(
        lambda: any(
            mode in (MODE_IDLE, MODE_MOVE) and not reflex for mode, reflex in _modes_after(states, t_confirm)
        ),
        3.0,
        "a state out of the safe stop after confirming Recover",
    )
    sub.undeclare()


def test_killing_the_controller_shows_stale(start_stack: Callable[..., Stack], page: Page) -> None:
    """Within ~1-2 s of the controller's death the page says stale (the banner on every panel).

    Bound: stale after 0.5 s of silence + one 0.1 s refresh + delivery; 2.5 s leaves room
    for a loaded CI machine and still catches a page that never notices.
    """
    stack = start_stack()
    open_dashboard(page, stack.url)
    wait_live(page)
    wait_responsive(page)
    assert stack.controller is not None
    t0 = time.monotonic()
    stack.controller.popen.kill()
    stack.controller.popen.wait(timeout=10)
    killed_at = datetime.datetime.now().strftime("%H:%M:%S.%f")[:-3]
    wait_attached(page, '.rabic-status[data-controller="stale"]', 10.0)
    elapsed = time.monotonic() - t0
    assert elapsed < 2.5, (
        f"the page showed stale {elapsed:.1f} s after the controller died (killed at {killed_at}; "
        f"the page's long tasks: {long_tasks(page)})"
    )
    banners = page.evaluate(
        "() => [...document.querySelectorAll('.rabic-status')].map((e) => e.dataset.controller)"
    )
    assert len(banners) >= 2 and set(banners) == {"stale"}, banners  # on top of every panel
    assert status(page)["robot"] == "live"
    # the tracking charts (telemetry) stop; the soak's end check must say so
    plots = plots_at_end(page_plots_line(page))
    assert plots is not None, "no charts on the page"
    assert {"θr − θ [mrad]", "θd − θ [mrad]"} <= set(plots["stuck"]), plots


def test_robot_selector_lists_discovered_robots(
    start_stack: Callable[..., Stack], page: Page, spawn: Callable[..., Any], hub: str
) -> None:
    """A second robot on the network appears in the selector (from liveliness/meta) and can be shown."""
    stack = start_stack(controller=False)
    other = spawn(
        "emulator2", "emulator", "--robot", "fr3-b", "--hub", hub, "--listen", f"tcp/127.0.0.1:{free_port()}"
    )
    other.wait_output("robot 'fr3-b'", 30.0)
    open_dashboard(page, stack.url)
    select = page.get_by_label("Robot", exact=True)
    select.wait_for(timeout=PAGE_TIMEOUT_S * 1e3)

    def offered() -> list[str]:
        select.click()
        options = [o.strip() for o in page.get_by_role("option").all_inner_texts()]
        page.keyboard.press("Escape")
        return options if {"fr3", "fr3-b"} <= set(options) else []

    wait_for(offered, PAGE_TIMEOUT_S, "both robots in the selector", poll_s=0.3)

    def choose() -> None:
        select.click()
        page.get_by_role("option", name="fr3-b").click()

    def shows_b() -> bool:
        if "fr3-b" in page.evaluate("() => document.querySelector('.rabic-status').textContent"):
            return True
        if select.input_value() != "fr3-b":  # the option's click did not take (the list was
            choose()  # still opening): a user clicks again; the dashboard is not at fault
        return False

    choose()
    wait_for(shows_b, PAGE_TIMEOUT_S, "the banner to show robot fr3-b", poll_s=0.2)

    # the round-trip chart, kept across the switch, follows fr3-b's health (no controller
    # here: the telemetry charts have nothing to show)
    def round_trip_live() -> dict[str, Any] | None:
        plots = plots_at_end(page_plots_line(page))
        return plots if plots is not None and "round trip [µs]" not in plots["stuck"] else None

    wait_for(round_trip_live, PAGE_TIMEOUT_S, "the round-trip chart live after the switch", poll_s=0.5)
