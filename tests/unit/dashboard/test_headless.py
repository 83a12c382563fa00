"""What the headless browser prints about its page, read back (dashboard.headless)."""

from __future__ import annotations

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
    assert out == {"js_heap_MB": [19.2, 20.3], "dom_nodes": [1225, 1225]}  # no leak: the floor holds
    leaking = [
        {**r, "page_memory": {"js_heap_MB": 20.0 + i, "dom_nodes": 1225 + i}} for i, r in enumerate(rows)
    ]
    out = page_memory_change(leaking, 60.0)
    assert out is not None and out["js_heap_MB"] == [20.0, 30.0] and out["dom_nodes"] == [1225, 1239]
    assert page_memory_change(rows[:2], 60.0) is None
