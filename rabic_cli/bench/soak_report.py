"""What `rabic bench soak` prints and writes: one line per row, the summary of the rows
(with the issue's goals checked), and a PNG of every series over time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rabic_cli.inspect_cmd import robot_missed_line

SHORT = {"emulator": "emu", "controller": "ctl", "recorder": "rec", "dashboard": "dash", "browser": "brw"}

RSS_GOAL_MB = 5.0
"""Goal: resident memory growth of each process over a soak [MB]."""
SUCCESS_RATE_GOAL = 0.95
MISS_RATE_GOAL = 0.001
DRIFT_GOAL = 1.1
"""Goal: max of φ̂ and ψ̂ over the last third ≤ this × the max over the middle third (the
issue's "last 10 minutes vs minutes 10-20" of a 30-minute soak)."""


def _fmt(x: float | None, spec: str = ".0f") -> str:
    return "-" if x is None else format(x, spec)


def _percent(fraction: float | None) -> str:
    return "-" if fraction is None else f"{100 * fraction:.4f} %"


def _peak(values: list[float] | None) -> float | None:
    return None if not values else max(values)


def row_line(row: dict[str, Any], n_rows: int | None) -> str:
    """The one line printed per row."""
    total = f"/{n_rows}" if n_rows else ""
    rtt = row["rtt_us"]
    cpu = " ".join(f"{SHORT.get(k, k)} {_fmt(v)}" for k, v in row["cpu_percent"].items())
    mem_key = "rss_floor_MB" if "rss_floor_MB" in row else "rss_MB"
    rss = " ".join(f"{SHORT.get(k, k)} {_fmt(v)}" for k, v in row[mem_key].items())
    head = f"[{row['index'] + 1}{total} {row['t_end_s'] / 60:5.1f} min]"
    parts = [
        f"cycles {row['cycles']} misses {row['misses']} run-max {row['consecutive_misses_max']}"
        f" sr-min {row['success_rate_min']:.2f} reflex {row['reflex_trips']}",
        f"rtt µs p50 {_fmt(rtt['p50'])} p99 {_fmt(rtt['p99'])} max {_fmt(rtt['max'])}",
        f"cpu % {cpu}"
        + "".join(f" {k} {_fmt(v, '.1f')}" for k, v in row.get("kernel_cpu_percent", {}).items()),
        f"rss MB {'floor ' if mem_key == 'rss_floor_MB' else ''}{rss}",
        f"|φ̂| {_fmt(_peak(row['phi_abs_max']), '.3f')} ψ̂ {_fmt(_peak(row['psi_max']), '.3f')}",
    ]
    rec = row.get("recording")
    if rec is not None:
        st = rec["state"]
        parts.append(f"rec state {st['recorded']}/{st['published']} lost {st['lost']}")
    return head + " " + " | ".join(parts)


def _max_over(rows: list[dict[str, Any]], key: str) -> list[float] | None:
    vals = [r[key] for r in rows if r[key] is not None]
    if not vals:
        return None
    return [max(v[j] for v in vals) for j in range(len(vals[0]))]


def drift(rows: list[dict[str, Any]], key: str) -> dict[str, Any] | None:
    """Per joint: the max of ``key`` over the middle and the last third of the rows and
    their ratio (None with fewer than 3 rows or no values)."""
    n = len(rows) // 3
    if n == 0:
        return None
    mid, last = _max_over(rows[n : 2 * n], key), _max_over(rows[len(rows) - n :], key)
    if mid is None or last is None:
        return None
    ratio = [round(b / a, 3) if a > 0 else None for a, b in zip(mid, last, strict=True)]
    worst = max((r for r in ratio if r is not None), default=None)
    return {"middle_third_max": mid, "last_third_max": last, "ratio": ratio, "worst_ratio": worst}


def rss_growth(rows: list[dict[str, Any]], warmup_s: float, key: str = "rss_MB") -> dict[str, float | None]:
    """Per process: ``key`` of the last row minus that of the first row after ``warmup_s``
    [MB]: for ``rss_MB`` (the RSS at the row's end) the first row that ends after it, for
    ``rss_floor_MB`` (the row's lowest reading) the first that starts after it, since its
    floor covers the whole row (soak s: the soak's own process at 58 MB early in its first
    minute, 70 MB at its end). None: fewer than two such rows, or rows without ``key`` (soaks
    before 2026-12-25 read the RSS at each row's end only)."""
    if key == "rss_MB":
        after = [r for r in rows if r["t_end_s"] >= warmup_s - 1e-6]
    else:
        after = [r for r in rows if r["t_end_s"] - r["seconds"] >= warmup_s - 1e-6]
    if len(after) < 2 or any(key not in r for r in after):
        return dict.fromkeys(rows[-1]["rss_MB"] if rows else {}, None)
    base, end = after[0][key], after[-1][key]
    return {k: None if base.get(k) is None or end.get(k) is None else round(end[k] - base[k], 1) for k in end}


def page_memory_change(rows: list[dict[str, Any]], warmup_s: float) -> dict[str, Any] | None:
    """The page's JavaScript heap [MB], its lowest reading in the first and in the last third
    of the rows after ``warmup_s``, and its DOM element count at the first and the last row
    (None: no browser, or fewer than three readings).

    The lowest, not the first and last: even after a forced collection the readings fall in
    two bands (~20 and ~36 MB, row to row, in a 15-minute soak), and a leak raises the floor.
    The floor alone is fragile where one third holds a low-band reading and the other none
    (soak o, 2026-12-25: floors 18.3 → 38.5 MB, every reading of both thirds but that one
    35–42 MB), and so is the median where the bands' shares change (a 15-minute soak:
    20.2 → 35.6 MB, floors 19.2 → 20.3). A leak raises every reading, so both the lowest
    and the highest of a third; a band present in one third only moves one of them.
    ``js_heap_growth_MB``, what the goal reads, is the smaller of the floor's and the
    peak's (``js_heap_peak_MB``) rise.
    """
    seen = [r["page_memory"] for r in rows if r["t_end_s"] >= warmup_s - 1e-6 and r.get("page_memory")]
    n = len(seen) // 3
    if n == 0:
        return None
    heaps = [m["js_heap_MB"] for m in seen]

    def floor(part: list[float | None]) -> float | None:
        known = [h for h in part if h is not None]
        return min(known) if known else None

    def peak(part: list[float | None]) -> float | None:
        known = [h for h in part if h is not None]
        return max(known) if known else None

    first, last = [floor(heaps[:n]), floor(heaps[-n:])], [peak(heaps[:n]), peak(heaps[-n:])]
    rises = [b[1] - b[0] for b in (first, last) if b[0] is not None and b[1] is not None]
    return {
        "js_heap_MB": first,
        "js_heap_peak_MB": last,
        "js_heap_growth_MB": round(min(rises), 2) if len(rises) == 2 else None,
        "dom_nodes": [seen[0]["dom_nodes"], seen[-1]["dom_nodes"]],
    }


def summarize(rows: list[dict[str, Any]], warmup_s: float) -> dict[str, Any]:
    """The whole soak from its rows."""
    cycles = sum(r["cycles"] for r in rows)
    misses = sum(r["misses"] for r in rows)
    p50s = sorted(r["rtt_us"]["p50"] for r in rows if r["rtt_us"]["p50"] is not None)
    growth = rss_growth(rows, warmup_s)
    return {
        "rows": len(rows),
        "seconds": round(rows[-1]["t_end_s"], 1) if rows else 0.0,
        "cycles": cycles,
        "misses": misses,
        "miss_rate": round(misses / cycles, 6) if cycles else None,
        "consecutive_misses_max": max((r["consecutive_misses_max"] for r in rows), default=0),
        "success_rate_min": min((r["success_rate_min"] for r in rows), default=1.0),
        "reflex_trips": sum(r["reflex_trips"] for r in rows),
        "rtt_us": {
            "p50_median_of_rows": p50s[len(p50s) // 2] if p50s else None,
            "p99_max_of_rows": max((r["rtt_us"]["p99"] for r in rows), default=None),
            "max": max((r["rtt_us"]["max"] for r in rows), default=None),
        },
        "cpu_percent_mean": {
            k: round(sum(r["cpu_percent"][k] or 0.0 for r in rows) / len(rows), 1)
            for k in (rows[0]["cpu_percent"] if rows else {})
        },
        "kernel_cpu_percent_mean": {
            k: round(sum(r["kernel_cpu_percent"][k] or 0.0 for r in rows) / len(rows), 2)
            for k in (rows[0].get("kernel_cpu_percent", {}) if rows else {})
        },
        "rss_MB_end": rows[-1]["rss_MB"] if rows else {},
        "rss_growth_MB": growth,
        "rss_floor_growth_MB": rss_growth(rows, warmup_s, "rss_floor_MB"),
        "rss_growth_after_s": warmup_s,
        "page_memory": page_memory_change(rows, warmup_s),
        "phi_abs_max": _max_over(rows, "phi_abs_max"),
        "psi_max": _max_over(rows, "psi_max"),
        "phi_drift": drift(rows, "phi_abs_max"),
        "psi_drift": drift(rows, "psi_max"),
    }


def goals(
    summary: dict[str, Any], recording: dict[str, Any] | None, page_live: bool | None
) -> dict[str, Any]:
    """The issue's goals for a soak, each True/False (None: not measured in this run).

    ``page_live``: at the end the page's banner said robot and controller live and every
    chart on screen still drew and advanced (``dashboard.headless.END_PLOTS_LINE``)."""
    # The browser is chromium standing in for the user's: its RSS moves by tens of MB with its
    # own caches while the page's JS heap and DOM stay flat (2026-12-24 soaks h, k, m, n:
    # +16.1, -26.6, +49.3, +10.0 MB, heap floors 23.4->20.5 ... 25.2->22.8 MB), so the
    # goal holds the project's processes to the RSS bound and the page to the same bound on
    # its JS heap (page_memory_change); the browser's RSS is reported, not a goal.
    # The goal reads the rows' floors (ProcessSampler: the recorder's RSS swings ~2.4 MB and
    # more within its 1 s chunk cycle, which one reading at a row's end cannot tell from a
    # leak); the end readings' difference is reported too.
    growth = [
        g for k, g in summary.get("rss_floor_growth_MB", {}).items() if g is not None and k != "browser"
    ]
    page = summary.get("page_memory")
    heap_growth = page.get("js_heap_growth_MB") if page else None
    drifts = [summary[k]["worst_ratio"] for k in ("phi_drift", "psi_drift") if summary[k] is not None]
    drifts = [d for d in drifts if d is not None]
    rate = summary["miss_rate"]
    return {
        "no_reflex": summary["reflex_trips"] == 0 and not summary.get("reflex_trips_at_stop"),
        f"success_rate_min>={SUCCESS_RATE_GOAL}": summary["success_rate_min"] >= SUCCESS_RATE_GOAL,
        f"miss_rate<={MISS_RATE_GOAL}": None if rate is None else rate <= MISS_RATE_GOAL,
        f"rss_floor_growth<={RSS_GOAL_MB}MB": (max(growth) <= RSS_GOAL_MB) if growth else None,
        f"page_heap_growth<={RSS_GOAL_MB}MB": None if heap_growth is None else heap_growth <= RSS_GOAL_MB,
        "recording_nothing_lost": None
        if recording is None
        else bool(recording["complete"] and all(v["lost"] == 0 for v in recording["kinds"].values())),
        f"estimates_drift<={DRIFT_GOAL}": (max(drifts) <= DRIFT_GOAL) if drifts else None,
        "dashboard_live_at_end": page_live,
    }


def summary_lines(s: dict[str, Any], recording: dict[str, Any] | None, checks: dict[str, Any]) -> list[str]:
    """The summary, printed at the end."""
    rtt = s["rtt_us"]
    rate = "-" if s["miss_rate"] is None else f"{100 * s['miss_rate']:.4f} %"
    lines = [
        f"soak: {s['seconds'] / 60:.1f} min in {s['rows']} rows, {s['cycles']} cycles",
        f"misses {s['misses']} ({rate}), longest run {s['consecutive_misses_max']}, "
        f"success rate min {s['success_rate_min']:.2f}, reflex trips {s['reflex_trips']}"
        + (f" (+{s['reflex_trips_at_stop']} while stopping)" if s.get("reflex_trips_at_stop") else ""),
        f"round trip µs: p50 {_fmt(rtt['p50_median_of_rows'])}, p99 ≤ {_fmt(rtt['p99_max_of_rows'])}, "
        f"max {_fmt(rtt['max'])}",
        "cpu % (mean): "
        + ", ".join(
            f"{k} {v}" for k, v in {**s["cpu_percent_mean"], **s.get("kernel_cpu_percent_mean", {})}.items()
        ),
        "rss MB at end: " + ", ".join(f"{k} {_fmt(v)}" for k, v in s["rss_MB_end"].items()),
        f"rss growth MB after {s['rss_growth_after_s']:.0f} s, the rows' floors: "
        + ", ".join(f"{k} {_fmt(v, '+.1f')}" for k, v in s.get("rss_floor_growth_MB", {}).items())
        + "; their end readings: "
        + ", ".join(f"{k} {_fmt(v, '+.1f')}" for k, v in s["rss_growth_MB"].items()),
    ]
    page = s.get("page_memory")
    if page:
        heap, nodes = page["js_heap_MB"], page["dom_nodes"]
        top = page.get("js_heap_peak_MB") or [None, None]
        lines.append(
            f"page after {s['rss_growth_after_s']:.0f} s: JS heap (first / last third) floor "
            f"{_fmt(heap[0], '.1f')} → {_fmt(heap[1], '.1f')} MB, peak {_fmt(top[0], '.1f')} → "
            f"{_fmt(top[1], '.1f')} MB (growth {_fmt(page.get('js_heap_growth_MB'), '+.1f')}), "
            f"DOM elements {nodes[0]} → {nodes[1]}"
        )
    plots = s.get("page_plots_at_end")
    if plots:
        stuck = ", ".join(plots["stuck"]) or "none"
        shown = f"{plots['live']} of {plots['shown']} on screen"
        lines.append(f"page's charts at the end: {shown} drawing and advancing (stuck: {stuck})")
    stalls = s.get("machine_stalls")
    if stalls:
        brackets = " / ".join(f"{when} {_percent(m['stalled_period_rate'])}" for when, m in stalls.items())
        lines.append(
            f"machine stalls ≥ {next(iter(stalls.values()))['stall_us']:g} µs, share of 1 ms periods: "
            f"{brackets} (the loop missed {rate}: see rabic_cli/bench/stalls.py)"
        )
        grids = [
            f"{when} {p['concentration']:.2f} at {p['period_ms']:.4f} ms ({p['stalls']} stalls, "
            f"chance {p['chance_level']:.2f})"
            for when, m in stalls.items()
            if (p := m.get("periodicity")) is not None
        ]
        if grids:
            lines.append("machine stalls on one phase of a ~100 ms period (1: all): " + " / ".join(grids))
    seen = s.get("observed_stalls")
    if seen:
        counts = " / ".join(
            f"≥ {ms} ms " + ", ".join(f"CPU {c} {n}" for c, n in per_cpu.items())
            for ms, per_cpu in seen["ge_ms_per_cpu"].items()
        )
        longest = ", ".join(f"CPU {c} {v:.1f}" for c, v in seen["max_ms_per_cpu"].items())
        lines.append(f"observed stalls over {seen['observed_s']:.0f} s: {counts}; longest ms: {longest}")
        if seen["trips"]:
            each = "; ".join(
                f"{d['t_s']:.1f} s: "
                + (", ".join(f"CPU {c} {ms:.1f} ms" for c, ms in d["stalls"]) or "no machine stall")
                for d in seen["trip_detail"]
            )
            lines.append(
                f"reflex trips during a machine stall ≥ 10 ms: {seen['trips_during_machine_stall']} "
                f"of {seen['trips']} ({each})"
            )
    for key, name in (("phi_abs_max", "max |φ̂|"), ("psi_max", "max ψ̂")):
        if s[key] is not None:
            d = s[key.split("_")[0] + "_drift"]
            ratio = "" if d is None else f" (last third / middle third: worst {d['worst_ratio']})"
            lines.append(f"{name} per joint: " + " ".join(f"{v:.3f}" for v in s[key]) + ratio)
    if recording is not None:
        kinds = ", ".join(f"{k} {v['recorded']}/{v['published']}" for k, v in recording["kinds"].items())
        lines.append(
            f"recording {recording['path']}: {'complete' if recording['complete'] else 'INCOMPLETE'}, "
            f"{recording['MB']:.0f} MB, recorded/published: {kinds}"
        )
        m = recording.get("misses")
        if m:
            lines.append(
                f"misses read from the recording: the robot counted {m['robot_counted']}; the controller "
                f"answered {m['controller_late_or_never_in_the_robots_span']} of them late or never, "
                f"{m['sent_in_time_arrived_late']} were sent in time and arrived late (`rabic inspect FILE`)"
            )
            if m.get("per_state"):
                lines.append("  " + robot_missed_line(m["per_state"]))
            for t in m["trips"]:
                b = t["before"]
                n = b["late"] + b["unanswered"] + b["in_time"]
                lines.append(
                    f"  trip at {t['t_s']:.3f} s of the recording: of the {n} states before it "
                    f"{b['late']} late, {b['unanswered']} never, {b['in_time']} in time (arrived late); "
                    f"`rabic inspect FILE --at {t['t_s']:.3f}`"
                )
    lines.append(
        "goals: "
        + ", ".join(f"{k} {'-' if v is None else 'ok' if v else 'FAILED'}" for k, v in checks.items())
    )
    return lines


def write_figure(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    """Every series of the rows over time, one panel each, to a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [r["t_end_s"] / 60.0 for r in rows]
    fig, axes = plt.subplots(4, 2, figsize=(12, 11), sharex=True)
    ax = axes[0][0]
    ax.plot(t, [r["misses"] for r in rows], marker=".", label="misses")
    ax.plot(t, [r["consecutive_misses_max"] for r in rows], marker=".", label="longest miss run")
    if all("observed_stalls_ge_ms" in r for r in rows):  # the observers watched the run
        for ms, style in (("1", ":"), ("10", "--")):
            counts = [r["observed_stalls_ge_ms"][ms] for r in rows]
            ax.plot(t, counts, style, color="tab:gray", label=f"CPU stalls ≥ {ms} ms (observed)")
    ax.set(ylabel="per row", title="deadline misses (x: reflex trips, right axis)")
    trips = ax.twinx()  # only the rows with trips; the axis from 0, so none reads as none
    n_trips = [r["reflex_trips"] for r in rows]
    at = [(x, n) for x, n in zip(t, n_trips, strict=True) if n]
    trips.plot([x for x, _ in at], [n for _, n in at], "x", color="tab:red")
    trips.set_ylim(0, max([1, *n_trips]) * 1.1)
    trips.yaxis.get_major_locator().set_params(integer=True)
    trips.set_ylabel("reflex trips", color="tab:red")
    ax = axes[0][1]
    ax.plot(t, [r["success_rate_min"] for r in rows], marker=".", color="tab:green")
    ax.set(ylabel="success rate min", title="control_command_success_rate (min per row)")
    ax = axes[1][0]
    for key in ("p50", "p99", "max"):
        ax.plot(t, [r["rtt_us"][key] for r in rows], marker=".", label=key)
    ax.set(ylabel="µs", yscale="log", title="round trip state → command")
    ax = axes[1][1]
    rec = [r.get("recording") for r in rows]
    if any(x is not None for x in rec):
        for kind in ("state", "command", "telemetry", "health"):
            ax.plot(t, [None if x is None else x[kind]["lost"] for x in rec], marker=".", label=kind)
    ax.set(ylabel="messages (cumulative)", title="lost in the recording")
    ax = axes[2][0]
    for name in rows[0]["cpu_percent"] if rows else {}:
        ax.plot(t, [r["cpu_percent"][name] for r in rows], marker=".", label=name)
    ax.set(ylabel="% of one core", title="CPU")
    ax = axes[2][1]
    ranged = bool(rows) and all("rss_floor_MB" in r for r in rows)
    for name in rows[0]["rss_MB"] if rows else {}:
        if not ranged:
            ax.plot(t, [r["rss_MB"][name] for r in rows], marker=".", label=name)
            continue
        floor = [r["rss_floor_MB"][name] for r in rows]
        peak = [r["rss_peak_MB"][name] for r in rows]
        (line,) = ax.plot(t, floor, marker=".", label=name)
        known = [
            (x, lo, hi) for x, lo, hi in zip(t, floor, peak, strict=True) if lo is not None and hi is not None
        ]
        if known:
            xs, los, his = zip(*known, strict=True)
            ax.fill_between(xs, los, his, color=line.get_color(), alpha=0.2, lw=0)
    ax.set(
        ylabel="MB",
        title="resident memory (RSS): each row's floor, shaded to its peak"
        if ranged
        else "resident memory (RSS)",
    )
    heap = [(r.get("page_memory") or {}).get("js_heap_MB") for r in rows]
    if any(h is not None for h in heap):
        axes[2][1].plot(t, heap, ls="--", marker=".", color="black", label="page JS heap")
    for ax, key, name in ((axes[3][0], "phi_abs_max", "max |φ̂|"), (axes[3][1], "psi_max", "max ψ̂")):
        vals = [r[key] for r in rows]
        if any(v is not None for v in vals):
            n = len(next(v for v in vals if v is not None))
            for j in range(n):
                ax.plot(
                    t, [None if v is None else v[j] for v in vals], marker=".", lw=0.9, label=f"joint {j + 1}"
                )
        ax.set(ylabel=name, xlabel="t [min]", yscale="log", title=f"{name} per joint (max per row)")
    for row_axes in axes:
        for a in row_axes:
            a.grid(alpha=0.3)
            if a.get_legend_handles_labels()[0]:
                a.legend(fontsize=7, ncol=2)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
