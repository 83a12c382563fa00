"""Fixtures for the browser tests: the real processes (reused from tests/integration) plus
Debian's chromium driven by Playwright.

Chromium is never downloaded: it is ``/usr/bin/chromium`` from Debian
(``deploy/install-system-deps.sh``, run by ``make test``), started headless with the flags
below and a fresh temporary profile. WebGL then runs on SwiftShader (software); do not add
``--use-gl=swiftshader``, which breaks it.

Screenshots go to ``$RABIC_ARTIFACTS_DIR`` (default ``test-artifacts/browser/`` in the
repository, ignored by git).
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, ViewportSize, sync_playwright

from dashboard.headless import CHROMIUM, CHROMIUM_ARGS
from tests.integration.conftest import Proc, free_port, hub, spawn, wait_for, zsession

__all__ = ["Proc", "free_port", "hub", "spawn", "wait_for", "zsession"]

VIEWPORT: ViewportSize = {"width": 1280, "height": 800}
LONG_TASKS_JS = """
window.__rabicLongTasks = [];
new PerformanceObserver((list) => {
  for (const e of list.getEntries()) window.__rabicLongTasks.push([Date.now(), Math.round(e.duration)]);
}).observe({type: 'longtask', buffered: true});
"""
"""Records the page's long tasks (end time [ms since epoch], duration [ms]) for diagnostics."""


def long_tasks(page: Page, min_ms: int = 500) -> list[tuple[str, int]]:
    """The page's long tasks of at least ``min_ms``, as (wall-clock end time, duration [ms])."""
    import datetime

    tasks = page.evaluate("() => window.__rabicLongTasks || []")
    return [
        (datetime.datetime.fromtimestamp(t / 1000).strftime("%H:%M:%S.%f")[:-3], int(d))
        for t, d in tasks
        if d >= min_ms
    ]


_LISTENING = re.compile(r"^dashboard listening on http://([\d.]+):(\d+)$", re.MULTILINE)


def artifacts_dir() -> Path:
    """Where the browser tests save screenshots."""
    default = Path(__file__).resolve().parents[2] / "test-artifacts" / "browser"
    path = Path(os.environ.get("RABIC_ARTIFACTS_DIR", default))
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    """Headless Debian chromium (fresh temporary profile), one per test module."""
    if not os.path.exists(CHROMIUM):
        pytest.fail(
            f"{CHROMIUM} missing: run deploy/install-system-deps.sh as root (apt-get install chromium)"
        )
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=list(CHROMIUM_ARGS))
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser: Browser) -> Iterator[Page]:
    """A page in a fresh browser context (no shared storage between tests)."""
    context = browser.new_context(viewport=VIEWPORT)
    context.add_init_script(LONG_TASKS_JS)
    pg = context.new_page()
    try:
        yield pg
    finally:
        context.close()


@dataclass
class Stack:
    """A robot emulator, a controller and a dashboard started for one test.

    Attributes:
        hub: the Zenoh rendezvous endpoint.
        robot: robot id.
        emulator, controller, dashboard: the processes.
        url: the dashboard's address.
    """

    hub: str
    robot: str
    emulator: Proc
    controller: Proc | None
    dashboard: Proc
    url: str


def dashboard_url(proc: Proc, timeout_s: float = 30.0) -> str:
    """Wait for the dashboard's "listening" line and return its URL (it binds port 0)."""
    proc.wait_output("dashboard listening on", timeout_s)
    m = wait_for(lambda: _LISTENING.search(proc.output()), 5.0, "the dashboard's port")
    return f"http://{m.group(1)}:{m.group(2)}/"


@pytest.fixture
def start_stack(spawn: Callable[..., Proc], hub: str) -> Callable[..., Stack]:
    """Start emulator + controller + a fresh dashboard (port 0) on the test's hub."""

    def start(model: str = "fr3", robot: str | None = None, controller: bool = True) -> Stack:
        rid = robot or model
        emu = spawn("emulator", "emulator", "--model", model, "--robot", rid, "--hub", hub)
        ctl = spawn("controller", "controller", "--robot", rid, "--hub", hub) if controller else None
        dash = spawn("dashboard", "dashboard", "--robot", rid, "--port", "0", "--hub", hub)
        emu.wait_output(f"robot {rid!r}", 30.0)
        if ctl is not None:
            ctl.wait_output(f"on robot {rid!r}", 30.0)
        return Stack(hub, rid, emu, ctl, dash, dashboard_url(dash))

    return start
