"""A headless browser on the dashboard: Debian's chromium driven by Playwright, for the
benchmarks (``rabic bench loop --dashboard``, the soak) and the browser tests.

Chromium is never downloaded: it is ``/usr/bin/chromium`` from Debian
(``deploy/install-system-deps.sh``), started headless with :data:`CHROMIUM_ARGS` (without
the background-networking flags it keeps trying to reach Google's hosts) and a fresh
profile. WebGL then runs on SwiftShader (software rendering: ~1.5 cores while the 3D view
draws, several seconds of shader compilation at page load).

``python -m dashboard.headless URL [--seconds S]`` keeps one page open (until SIGTERM) and
prints :data:`READY_LINE` once the page shows the robot and the controller live; a
benchmark starts it as a child process so its CPU use can be pinned and measured apart.
With ``--memory-every S`` it also prints the page's own memory every S seconds
(:data:`PAGE_MEMORY_LINE`: the JavaScript heap in use and the DOM's element count), which
tells a page that leaks from a browser whose resident memory grows by itself (caches,
software WebGL): the soak samples the browser's RSS and these side by side.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from dashboard.html import ROBOT_TIME_LABEL
from rabic_contract.errors import RabicError

if TYPE_CHECKING:
    from playwright.sync_api import Page

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
READY_LINE = "browser page live"
SCREENSHOT_FAILED_LINE = "browser screenshot failed"
SCREENSHOT_TIMEOUT_MS = 90_000
"""How long the end's screenshot may take (the soak gives the browser 150 s to stop)."""
END_LIVE_LINE = "browser page still live at the end"
END_DEAD_LINE = "browser page not live at the end"
"""What ``--check-at-end`` prints when the page is closed (SIGTERM or ``--seconds``)."""
LIVE_JS = (
    "() => { const el = document.querySelector('.rabic-status');"
    " return el !== null && el.dataset.robot === 'live' && el.dataset.controller === 'live'; }"
)
"""True once the dashboard's status banner says both the robot and the controller are live."""
PAGE_MEMORY_JS = (
    "() => { if (window.gc) window.gc();"
    " return { heap: performance.memory ? performance.memory.usedJSHeapSize : null,"
    " nodes: document.getElementsByTagName('*').length }; }"
)
"""The page's JavaScript heap in use [bytes] (Chromium's ``performance.memory``) right after
a full collection, and its number of DOM elements. Without the collection a reading lands
anywhere on the collector's sawtooth (28, 47, 65, 25 MB in four readings a minute apart);
after it, the heap is what the page holds. ``--memory-every`` starts chromium with
:data:`MEMORY_ARGS` for both."""
MEMORY_ARGS = ("--enable-precise-memory-info", "--js-flags=--expose-gc")
PAGE_MEMORY_LINE = "page memory"
PAGE_MEMORY_RX = re.compile(PAGE_MEMORY_LINE + r": js_heap_MB (\S+) dom_nodes (\d+)")
"""What ``--memory-every`` prints, and how a reader finds it again."""


PLOTS_JS = """(timeLabel) => Object.values((window.__viserTestpoints || {}).uplots || {}).map((u) => {
  const c = u.chart;
  const el = c.root.querySelector('.u-title');
  const x = c.data[0] || [];
  const last = c.series.length - 1;
  const timed = last > 0 && c.series[last].label === timeLabel;
  const t = timed ? c.data[last] || [] : x;
  const drawnSeries = timed ? last : c.data.length;
  let finite = 0;
  for (let s = 1; s < drawnSeries; s++) for (const v of c.data[s]) if (Number.isFinite(v)) finite++;
  const cv = c.ctx.canvas;
  let drawn = 0;
  if (cv.width > 0 && cv.height > 0) {
    const d = c.ctx.getImageData(0, 0, cv.width, cv.height).data;
    for (let i = 0; i < d.length; i += 4) {
      const hi = Math.max(d[i], d[i + 1], d[i + 2]), lo = Math.min(d[i], d[i + 1], d[i + 2]);
      if (d[i + 3] > 128 && hi - lo > 80) drawn++;
    }
  }
  return {title: el ? el.textContent : '', shown: c.root.offsetParent !== null, points: x.length,
          finite, x_first: x.length ? x[0] : null, x_last: x.length ? x[x.length - 1] : null,
          t_last: t.length && Number.isFinite(t[t.length - 1]) ? t[t.length - 1] : null,
          scale_x: [c.scales.x.min, c.scales.x.max],
          scale_y: c.scales.y ? [c.scales.y.min, c.scales.y.max] : null,
          created: u.createCount, drawn_px: drawn};
})"""
"""Every uPlot chart of the page (viser's ``__viserTestpoints.uplots``): its title, whether
it is on screen (its tab open), its points, finite values (of the drawn series), oldest
and newest x (seconds before its newest row: ≤ 0), the newest row's robot time (the hidden
:data:`~dashboard.html.ROBOT_TIME_LABEL` series; x itself for a chart without one), its x
and y scales, how often viser created it and the pixels its canvas has in colour. The
series are drawn in the palette's colours; grid, axes and text are grey, so a chart that
shows nothing has none. Takes the label as its argument (:func:`read_plots`)."""
PLOTS_ADVANCE_MS = 2000
"""At the end the charts are read twice this far apart [ms]: each on screen must advance."""
END_PLOTS_LINE = "browser plots at the end"
END_PLOTS_RX = re.compile(END_PLOTS_LINE + r": shown (\d+) live (\d+) stuck (\[.*\])")


Reading = list[dict[str, Any]]
"""One :data:`PLOTS_JS` reading: a dict per chart."""


def read_plots(page: Page) -> Reading:
    """One :data:`PLOTS_JS` reading of ``page`` now."""
    out: Reading = page.evaluate(PLOTS_JS, ROBOT_TIME_LABEL)
    return out


def _stuck(*readings: Reading) -> list[dict[str, Any]]:
    """The charts on screen in the last reading that are not live between any two readings
    that follow each other: fewer than two points, no finite value, no colour on the canvas,
    or no newer robot time than in the reading before (details as in the last reading)."""
    bad: set[str] | None = None
    for before, now in itertools.pairwise(readings):
        prev = {p["title"]: p.get("t_last") for p in before}
        titles = set()
        for p in now:
            last, t = prev.get(p["title"]), p.get("t_last")
            advanced = t is not None and (last is None or t > last)
            if p["shown"] and not (p["points"] >= 2 and p["finite"] > 0 and p["drawn_px"] > 0 and advanced):
                titles.add(p["title"])
        bad = titles if bad is None else bad & titles
    return [p for p in readings[-1] if p["shown"] and p["title"] in (bad or set())]


def plots_line(*readings: Reading) -> str:
    """One :data:`END_PLOTS_LINE` from two or more :data:`PLOTS_JS` readings: of the charts on
    screen in the last, how many are live and the titles of the others (:func:`_stuck`)."""
    shown = sum(1 for p in readings[-1] if p["shown"])
    stuck = _stuck(*readings)
    titles = json.dumps([p["title"] for p in stuck], ensure_ascii=False)
    return f"{END_PLOTS_LINE}: shown {shown} live {shown - len(stuck)} stuck {titles}"


def stuck_chart_lines(*readings: Reading) -> list[str]:
    """For each chart :func:`plots_line` calls stuck, one line with what the page holds for it
    (its data's time span against its x scale: where the cause is to be looked for)."""
    return [
        f"{END_PLOTS_LINE}, stuck: {p['title']}: points {p['points']} finite {p['finite']} "
        f"drawn_px {p['drawn_px']} data x {p.get('x_first')}..{p['x_last']} "
        f"robot time {p.get('t_last')} scale x {p.get('scale_x')} y {p.get('scale_y')} "
        f"created {p.get('created')}"
        for p in _stuck(*readings)
    ]


def plots_at_end(output: str) -> dict[str, Any] | None:
    """The :data:`END_PLOTS_LINE` in a browser's ``output``, parsed (None: none)."""
    m = END_PLOTS_RX.search(output)
    if m is None:
        return None
    return {"shown": int(m.group(1)), "live": int(m.group(2)), "stuck": json.loads(m.group(3))}


def page_plots_line(page: Page) -> str:
    """:func:`plots_line` for ``page`` now, then the :func:`stuck_chart_lines` (takes
    :data:`PLOTS_ADVANCE_MS`, twice that when a chart fails the first look: it is stuck only
    if it fails the second too. In a 30-minute soak one chart was blank in one reading of
    60, with finite data on its scale, and drew again in the next; one blank reading at the
    end must not call the page dead.)"""
    readings = [read_plots(page)]
    for _ in range(2):
        page.wait_for_timeout(PLOTS_ADVANCE_MS)
        readings.append(read_plots(page))
        if not _stuck(*readings):
            break
    return "\n".join([plots_line(*readings), *stuck_chart_lines(*readings)])


class BrowserMissing(RabicError, FileNotFoundError):
    """Debian's chromium is not installed."""


def require_chromium() -> str:
    """The chromium executable.

    Raises:
        BrowserMissing: it is not installed (with how to install it).
    """
    if not os.path.exists(CHROMIUM):
        raise BrowserMissing(
            f"{CHROMIUM} missing: run deploy/install-system-deps.sh (apt-get install chromium)"
        )
    return CHROMIUM


PLOTS_WATCH_LINE = "browser plots stuck"


@dataclass
class PlotsWatch:
    """The charts read with each memory reading (:data:`PLOTS_JS`): when the set of stuck
    charts changes against the reading before, a :data:`PLOTS_WATCH_LINE` with the time
    since the first reading and the :func:`stuck_chart_lines`, so a soak's log says when a
    chart stopped, and how it looked then, not only that it had by the end."""

    previous: list[dict[str, Any]] | None = None
    stuck: list[str] = field(default_factory=list)
    t0: float | None = None

    def check(self, plots: list[dict[str, Any]], now: float) -> list[str]:
        """Lines to print for this reading (none while nothing changes)."""
        if self.previous is None or self.t0 is None:
            self.previous, self.t0 = plots, now
            return []
        titles = [p["title"] for p in _stuck(self.previous, plots)]
        lines = []
        if titles != self.stuck:
            age = f"{now - self.t0:.0f} s"
            lines = [f"{PLOTS_WATCH_LINE} after {age}: {json.dumps(titles, ensure_ascii=False)}"]
            lines += stuck_chart_lines(self.previous, plots)
            self.stuck = titles
        self.previous = plots
        return lines


PUMP_MS = 1000
"""While the page stays open, Playwright's connection is served this often [ms]."""


def page_memory_line(page: Page) -> str:
    """One :data:`PAGE_MEMORY_LINE` for ``page`` now."""
    m = page.evaluate(PAGE_MEMORY_JS)
    heap = "-" if m.get("heap") is None else f"{m['heap'] / 1e6:.2f}"
    return f"{PAGE_MEMORY_LINE}: js_heap_MB {heap} dom_nodes {int(m['nodes'])}"


def last_page_memory(output: str) -> dict[str, float | int | None] | None:
    """The last :data:`PAGE_MEMORY_LINE` in a browser's ``output``, parsed (None: none yet)."""
    matches = PAGE_MEMORY_RX.findall(output)
    if not matches:
        return None
    heap, nodes = matches[-1]
    return {"js_heap_MB": None if heap == "-" else float(heap), "dom_nodes": int(nodes)}


def _keep_open(
    page: Page, stop: threading.Event, seconds: float | None, memory_every_s: float | None
) -> None:
    """Until ``stop`` or ``seconds``, in Playwright's own waits: they dispatch what the
    browser sends meanwhile. Blocked outside Playwright (``stop.wait()``), the sync API
    serves nothing, the browser's events pile up in its driver for the whole run, and at
    the end the page's check and screenshot wait behind them: after a 30-minute soak neither
    came within the 60 s the soak gives the browser to stop."""
    deadline = None if seconds is None else time.monotonic() + seconds
    next_memory = time.monotonic() if memory_every_s else None
    watch = PlotsWatch()
    while not stop.is_set():
        if next_memory is not None and memory_every_s and time.monotonic() >= next_memory:
            print(page_memory_line(page), flush=True)
            for line in watch.check(read_plots(page), time.monotonic()):
                print(line, flush=True)
            next_memory += memory_every_s
        left_ms = PUMP_MS if deadline is None else min(PUMP_MS, (deadline - time.monotonic()) * 1e3)
        if left_ms <= 0:
            return
        page.wait_for_timeout(left_ms)


def browse(
    url: str, seconds: float | None, screenshot: str | None = None, memory_every_s: float | None = None
) -> int:
    """Open ``url`` in headless chromium and keep it open (until SIGTERM or ``seconds``).

    Prints :data:`READY_LINE` once the page shows the robot and the controller live; with
    ``screenshot``, at the end whether it still does (:data:`END_LIVE_LINE` or
    :data:`END_DEAD_LINE`: the status banner), whether its charts still draw and advance
    (:data:`END_PLOTS_LINE`) and a PNG of the page to that file; with ``memory_every_s``, a
    :data:`PAGE_MEMORY_LINE` that often from then on, and a :data:`PLOTS_WATCH_LINE` when
    the charts that do not advance change (:class:`PlotsWatch`).
    """
    from playwright.sync_api import Error as PlaywrightError
    from playwright.sync_api import sync_playwright

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    with sync_playwright() as pw:
        args = [*CHROMIUM_ARGS, *(MEMORY_ARGS if memory_every_s else ())]
        browser = pw.chromium.launch(executable_path=require_chromium(), headless=True, args=args)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(url)
            page.wait_for_function(LIVE_JS, timeout=120_000, polling=250)
            print(READY_LINE, flush=True)
            _keep_open(page, stop, seconds, memory_every_s)
            if screenshot:
                live = bool(page.evaluate(LIVE_JS))
                print(END_LIVE_LINE if live else END_DEAD_LINE, flush=True)
                print(page_plots_line(page), flush=True)
                try:
                    # the page draws its 3D view in software: on a loaded machine a frame for
                    # the screenshot took over 30 s (soak n), Playwright's default timeout
                    page.screenshot(path=screenshot, animations="disabled", timeout=SCREENSHOT_TIMEOUT_MS)
                except PlaywrightError as exc:
                    print(f"{SCREENSHOT_FAILED_LINE}: {str(exc).splitlines()[0]}", flush=True)
        finally:
            browser.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m dashboard.headless URL [--seconds S]``."""
    p = argparse.ArgumentParser(prog="python -m dashboard.headless", description=__doc__.split("\n\n")[0])
    p.add_argument("url")
    p.add_argument("--seconds", type=float, help="close after this long (default: until SIGTERM)")
    p.add_argument(
        "--screenshot", help="at the end: say whether the page and its charts are still live, save it here"
    )
    p.add_argument("--memory-every", type=float, metavar="S", help="print the page's memory every S seconds")
    ns = p.parse_args(argv)
    if ns.memory_every is not None and not ns.memory_every > 0:
        p.error(f"--memory-every: got {ns.memory_every}, want a time > 0 [s]")
    return browse(ns.url, ns.seconds, ns.screenshot, ns.memory_every)


if __name__ == "__main__":
    sys.exit(main())
