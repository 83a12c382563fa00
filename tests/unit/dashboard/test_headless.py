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
