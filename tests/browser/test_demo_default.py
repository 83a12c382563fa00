"""`make demo` as a new user runs it: `rabic up` with no option, then a browser on the page.

The first round's defaults tripped the communication reflex within ~2 s of a headless
chromium opening the dashboard on this 2-core machine (the page's software rendering took
~1.5 cores). With real time on by default the loop must keep its deadlines while the page
loads and renders. The bound is generous (CI machines are loaded too): no reflex from the
page's load on, and under 1 % of the cycles missed while the page is live (the
benchmark's goal is 0.1 %).

What the software cannot keep is a machine that takes a CPU away: on a VM a vCPU the host
holds for 20 ms trips the reflex of any 1 kHz loop, as it would a real FR3's. So observers
above the loop's priority (:class:`~rabic_cli.bench.stalls.Observers`) watch every CPU
through each attempt. A reflex with no CPU stalled for at least 10 ms around it
(:func:`~rabic_cli.bench.stalls.stalls_at_trip`) fails the test at once; one during such a
stall is reported as a warning and the attempt repeated once, with a fresh page load (a
second such stall fails it too).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import pytest
import zenoh
from playwright.sync_api import Browser

from rabic_cli.bench.stalls import REFLEX_STALL_NS, Observed, Observers, stalls_at_trip
from rabic_contract.client import control_request
from rabic_contract.codec import decode_health
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import VERB_RECOVER, HealthMsg
from tests.browser.conftest import VIEWPORT, Proc, free_port, wait_for
from tests.integration.conftest import Collector

pytestmark = pytest.mark.browser

PAGE_SECONDS = 20.0


def _first_trip(health: list[HealthMsg], after_seq: int) -> tuple[HealthMsg, HealthMsg] | None:
    """The last health message without a reflex and the first with one, after ``after_seq``."""
    prev = None
    for h in health:
        if h.seq > after_seq and h.reflex and prev is not None and not prev.reflex:
            return prev, h
        prev = h
    return None


def _attempt(
    browser: Browser, url: str, health: Collector
) -> tuple[HealthMsg, HealthMsg, HealthMsg, Observed]:
    """Load the page in a fresh context and keep it live for :data:`PAGE_SECONDS`, with every
    CPU observed; the health messages before the load, when the page was live and at the
    end, and what the observers saw."""
    observers = Observers(PAGE_SECONDS + 120.0)  # stopped when the attempt ends
    context = browser.new_context(viewport=VIEWPORT)
    try:
        before: HealthMsg = health.last()
        page = context.new_page()
        page.goto(url)
        page.wait_for_function(
            "() => { const el = document.querySelector('.rabic-status');"
            " return el !== null && el.dataset.robot === 'live' && el.dataset.controller === 'live'; }",
            timeout=90_000,
        )
        start: HealthMsg = health.last()
        page.wait_for_timeout(PAGE_SECONDS * 1000)  # the page renders the robot meanwhile
        end: HealthMsg = health.last()
    finally:
        context.close()
        seen = observers.stop()
    return before, start, end, seen


def test_rabic_up_defaults_keep_deadlines_with_a_browser_on_the_page(
    spawn: Callable[..., Proc], hub: str, zsession: zenoh.Session, browser: Browser
) -> None:
    port = free_port()
    health = Collector(decode_health)
    sub = zsession.declare_subscriber(RobotKeys.for_robot("fr3").health, health)
    up = spawn("up", "up", "--port", str(port), "--hub", hub)

    def driven() -> HealthMsg | None:
        h: HealthMsg | None = health.last()
        return h if h is not None and h.lease_holder and not h.reflex and h.mode == "move" else None

    wait_for(lambda: (h := driven()) is not None and h.cycles > 500, 60.0, "the robot driven")
    for attempt in (1, 2):
        before, start, end, seen = _attempt(browser, f"http://127.0.0.1:{port}/", health)
        trip = _first_trip(health.snapshot(), before.seq)
        if trip is None:
            break
        prev, first = trip
        stalls = stalls_at_trip(seen, prev.t_send_ns, first.t_send_ns)
        where = ", ".join(f"CPU {cpu} {length / 1e6:.1f} ms" for cpu, _, length in stalls)
        assert stalls, (
            f"reflex {first.reflex_reason} (by tick {first.tick}) with a browser on the page, and "
            f"no CPU stalled ≥ {REFLEX_STALL_NS / 1e6:.0f} ms around it "
            f"(observers at real-time priority: {seen.rt})"
        )
        assert attempt == 1, f"a second reflex during a machine stall ({where}): the machine stalls too often"
        warnings.warn(
            f"attempt 1: reflex by tick {first.tick} during a machine stall ({where}); "
            "recovering and loading the page again",
            stacklevel=1,
        )
        control_request(zsession, "fr3", "test", VERB_RECOVER, timeout_s=2.0)
        wait_for(driven, 30.0, "the robot driven again after recover")
    sub.undeclare()
    assert up.alive(), up.output()[-2000:]
    assert seen.rt, "the stall observers did not get real-time priority"
    assert not end.reflex, f"reflex {end.reflex_reason} with a browser on the page"
    assert end.mode == "move"
    cycles, misses = end.cycles - start.cycles, end.misses - start.misses
    assert cycles > 0.8 * PAGE_SECONDS * 1000, cycles
    assert misses < 0.01 * cycles, f"{misses} of {cycles} cycles missed while the page was live"
