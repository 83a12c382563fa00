"""What the headless browser prints about its page, read back (dashboard.headless)."""

from __future__ import annotations

from typing import Any

from dashboard.headless import last_page_memory


def test_the_last_page_memory_line_is_read_back() -> None:
    out = (
        "browser page live\n"
        "page memory: js_heap_MB 21.50 dom_nodes 812\n"
        "some log line\n"
        "page memory: js_heap_MB 22.75 dom_nodes 815\n"
    )
    assert last_page_memory(out) == {"js_heap_MB": 22.75, "dom_nodes": 815}


def test_a_page_without_a_heap_figure_still_gives_its_elements() -> None:
    assert last_page_memory("page memory: js_heap_MB - dom_nodes 9\n") == {"js_heap_MB": None, "dom_nodes": 9}


def test_no_line_yet_is_none() -> None:
    assert last_page_memory("browser page live\n") is None


def test_the_soak_reports_the_page_heap_floor_of_the_first_and_last_third() -> None:
    from rabic_cli.bench.soak_report import page_memory_change

    heaps = [28.3, 20.2, 19.2, 37.2, 20.1, 20.3, 18.7, 35.5, 20.1, 21.4, 20.3, 35.6, 36.6, 35.5, 36.1]
    rows = [
        {"t_end_s": 60.0 * (i + 1), "page_memory": {"js_heap_MB": h, "dom_nodes": 1225}}
        for i, h in enumerate(heaps)
    ]
    out = page_memory_change(rows, 60.0)
    # no leak: the floor holds (the last third's median is in the high band: 35.6 against 20.2)
    assert out == {
        "js_heap_MB": [19.2, 20.3],
        "js_heap_peak_MB": [37.2, 36.6],
        "js_heap_growth_MB": -0.6,
        "dom_nodes": [1225, 1225],
    }
    leaking = [
        {**r, "page_memory": {"js_heap_MB": 20.0 + i, "dom_nodes": 1225 + i}} for i, r in enumerate(rows)
    ]
    out = page_memory_change(leaking, 60.0)
    assert out is not None and out["js_heap_MB"] == [20.0, 30.0] and out["dom_nodes"] == [1225, 1239]
    assert out["js_heap_peak_MB"] == [24.0, 34.0] and out["js_heap_growth_MB"] == 10.0
    assert page_memory_change(rows[:2], 60.0) is None


def _chart(title: str, t_last: float | None, *, shown: bool = True, drawn_px: int = 900) -> dict[str, Any]:
    """A chart's reading; ``t_last``: its newest row's robot time (None: no data)."""
    return {
        "title": title,
        "shown": shown,
        "points": 0 if t_last is None else 500,
        "finite": 0 if t_last is None else 3500,
        "x_last": None if t_last is None else 0.0,
        "t_last": t_last,
        "drawn_px": drawn_px,
    }


def test_charts_that_advance_and_draw_are_live_the_others_stuck() -> None:
    from dashboard.headless import plots_at_end, plots_line, stuck_chart_lines

    first = [
        _chart("θr − θ [mrad]", 1801.8),
        _chart("round trip [µs]", 1801.8),
        _chart("φ̂", 10.0, shown=False),
    ]
    second = [
        _chart("θr − θ [mrad]", 1802.6, drawn_px=0),  # new data, nothing on the canvas
        _chart("round trip [µs]", 1801.8),  # drawn, but frozen
        _chart("φ̂", 10.0, shown=False),  # a closed tab: not counted
        _chart("contact force [N]", 1803.0),
    ]
    line = plots_line(first, second)
    assert plots_at_end("noise\n" + line + "\n") == {
        "shown": 3,
        "live": 1,
        "stuck": ["θr − θ [mrad]", "round trip [µs]"],
    }
    live = plots_line(first, [_chart("θr − θ [mrad]", 1802.6), _chart("round trip [µs]", 1802.5)])
    assert plots_at_end(live) == {"shown": 2, "live": 2, "stuck": []}
    empty = plots_line([], [_chart("empty", None)])
    assert plots_at_end(empty) == {"shown": 1, "live": 0, "stuck": ["empty"]}
    assert plots_at_end("browser page still live at the end\n") is None
    # and, for each stuck chart, what the page holds for it
    details = stuck_chart_lines(first, second)
    assert len(details) == 2 and details[0].startswith("browser plots at the end, stuck: θr − θ [mrad]:")
    assert "drawn_px 0" in details[0] and "robot time 1802.6" in details[0]
    assert plots_at_end("\n".join(details)) is None  # not taken for the summary line


def test_the_plots_watch_says_when_a_chart_stops_and_when_it_comes_back() -> None:
    from dashboard.headless import PLOTS_WATCH_LINE, PlotsWatch

    watch = PlotsWatch()
    readings = [
        [_chart("θr − θ [mrad]", 10.0), _chart("round trip [µs]", 10.0)],
        [_chart("θr − θ [mrad]", 40.0), _chart("round trip [µs]", 40.0)],  # both advance: quiet
        [_chart("θr − θ [mrad]", 40.0), _chart("round trip [µs]", 70.0)],  # one froze
        [_chart("θr − θ [mrad]", 40.0), _chart("round trip [µs]", 100.0)],  # still: said once
        [_chart("θr − θ [mrad]", 130.0), _chart("round trip [µs]", 130.0)],  # back
    ]
    out = [watch.check(r, 30.0 * i) for i, r in enumerate(readings)]
    assert out[0] == [] and out[1] == [] and out[3] == []
    assert out[2][0] == f'{PLOTS_WATCH_LINE} after 60 s: ["θr − θ [mrad]"]'
    assert len(out[2]) == 2 and "robot time 40.0" in out[2][1]
    assert out[4] == [f"{PLOTS_WATCH_LINE} after 120 s: []"]


def test_a_chart_blank_in_one_reading_only_is_not_stuck() -> None:
    from dashboard.headless import plots_at_end, plots_line, stuck_chart_lines

    first = [_chart("τ_ext", 10.0), _chart("θr − θ", 10.0)]
    second = [_chart("τ_ext", 12.0, drawn_px=0), _chart("θr − θ", 10.0)]  # both fail this look
    third = [_chart("τ_ext", 14.0), _chart("θr − θ", 10.0)]  # τ_ext draws again; θr − θ frozen
    two = plots_at_end(plots_line(first, second))
    assert two is not None and two["stuck"] == ["τ_ext", "θr − θ"]
    assert plots_at_end(plots_line(first, second, third)) == {"shown": 2, "live": 1, "stuck": ["θr − θ"]}
    details = stuck_chart_lines(first, second, third)
    assert len(details) == 1 and "θr − θ" in details[0]
