"""`make demo` as a new user runs it: `rabic up` with no option, then a browser on the page.

The first round's defaults tripped the communication reflex within ~2 s of a headless
chromium opening the dashboard on this 2-core machine (the page's software rendering took
~1.5 cores). With real time on by default the loop must keep its deadlines while the page
renders. The bound is generous (CI machines are loaded too): no reflex, and under 1 % of the
cycles missed while the page is live (the benchmark's goal is 0.1 %).
"""

from __future__ import annotations

import pytest
import zenoh
from playwright.sync_api import Page

from rabic_contract.codec import decode_health
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import HealthMsg
from tests.browser.conftest import Proc, free_port, wait_for
from tests.integration.conftest import Collector

pytestmark = pytest.mark.browser

PAGE_SECONDS = 20.0


def test_rabic_up_defaults_keep_deadlines_with_a_browser_on_the_page(
    spawn: object, hub: str, zsession: zenoh.Session, page: Page
) -> None:
    port = free_port()
    health = Collector(decode_health)
    sub = zsession.declare_subscriber(RobotKeys.for_robot("fr3").health, health)
    up: Proc = spawn("up", "up", "--port", str(port), "--hub", hub)  # type: ignore[operator]
    first: HealthMsg = wait_for(
        lambda: next((h for h in reversed(health.snapshot()) if h.lease_holder and h.cycles > 500), None),
        60.0,
        "the robot driven by the controller",
    )
    page.goto(f"http://127.0.0.1:{port}/")
    page.wait_for_function(
        "() => { const el = document.querySelector('.rabic-status');"
        " return el !== null && el.dataset.robot === 'live' && el.dataset.controller === 'live'; }",
        timeout=90_000,
    )
    start = health.last()
    page.wait_for_timeout(PAGE_SECONDS * 1000)  # the page renders the robot meanwhile
    end = health.last()
    sub.undeclare()
    assert up.alive(), up.output()[-2000:]
    assert not end.reflex, f"reflex {end.reflex_reason} with a browser on the page"
    assert end.mode == "move"
    cycles, misses = end.cycles - start.cycles, end.misses - start.misses
    assert cycles > 0.8 * PAGE_SECONDS * 1000, (cycles, first.cycles)
    assert misses < 0.01 * cycles, f"{misses} of {cycles} cycles missed while the page was live"
