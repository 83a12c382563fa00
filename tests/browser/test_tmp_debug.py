import time
from tests.browser.test_dashboard_browser import open_dashboard, wait_live, wait_responsive
from tests.browser.conftest import long_tasks

CC = "() => Object.values(window.__viserTestpoints.uplots).map(u => [u.chart.root.querySelector('.u-title').textContent.slice(0,6), u.createCount, u.chart.width])"

def test_dbg(start_stack, page):
    stack = start_stack()
    open_dashboard(page, stack.url)
    wait_live(page)
    wait_responsive(page)
    print("before", page.evaluate(CC))
    print("html before", page.evaluate("() => document.querySelector('.rabic-status').outerHTML.length"))
    cdp = page.context.new_cdp_session(page)
    cdp.send("Profiler.enable"); cdp.send("Profiler.setSamplingInterval", {"interval": 1000}); cdp.send("Profiler.start")
    stack.controller.popen.kill()
    t0 = time.monotonic()
    page.wait_for_selector('.rabic-status[data-controller="stale"]', state="attached", timeout=20_000)
    print("stale after", time.monotonic() - t0)
    print("after", page.evaluate(CC))
    print(long_tasks(page))
    time.sleep(3)
    prof = cdp.send("Profiler.stop")["profile"]
    import collections
    nodes = {n["id"]: n for n in prof["nodes"]}
    self_t = collections.Counter()
    for sid in prof["samples"]:
        n = nodes[sid]; cf = n["callFrame"]
        self_t[(cf["functionName"] or "(anon)") + " " + cf["url"].rsplit("/",1)[-1][:30] + ":" + str(cf["lineNumber"])] += 1
    print("TOP", self_t.most_common(25))
    # inclusive by walking parents
    parent = {}
    for n in prof["nodes"]:
        for c in n.get("children", []): parent[c] = n["id"]
    incl = collections.Counter()
    for sid in prof["samples"]:
        seen=set(); x=sid
        while x in nodes:
            cf=nodes[x]["callFrame"]; k=(cf["functionName"] or "(anon)")+":"+str(cf["lineNumber"])
            if k not in seen: incl[k]+=1; seen.add(k)
            x=parent.get(x)
    print("INCL", incl.most_common(40))
    page.screenshot(path="/tmp/probe/dbg.png")
