"""Browser test of the doors: Playwright drives Debian Chromium against the real view and API.

* without the token the view shows nothing and its WebSocket is refused;
* a page from another origin (here another server on 127.0.0.1, the same
  *site*, so SameSite cookies do not help) can neither connect to viser nor
  change state through the API, although the browser holds the operator's cookie;
* an observer can press the E-stop but not move a gain, reset or start;
* taking over control from another operator is explicit and logged.
"""

from __future__ import annotations

import http.server
import threading
import time

import httpx
import pytest

from _served import ARGS, CHROMIUM, require_chromium, served_console

pytestmark = pytest.mark.browser


EVIL_JS = """
async ([viewPort, apiPort, proto]) => {
  const out = {};
  out.ws = await new Promise((resolve) => {
    const ws = new WebSocket(`ws://127.0.0.1:${viewPort}`, [proto]);
    let opened = false;
    ws.onopen = () => { opened = true; };
    ws.onmessage = () => { resolve("message"); };
    ws.onclose = () => resolve(opened ? "opened-then-closed" : "refused");
    setTimeout(() => resolve(opened ? "open" : "timeout"), 5000);
  });
  const api = `http://127.0.0.1:${apiPort}`;
  const attempt = async (path, init) => {
    try { const r = await fetch(api + path, {credentials: "include", ...init}); return r.type === "opaque" ? "opaque" : r.status; }
    catch (e) { return "blocked"; }
  };
  out.reset = await attempt("/api/estop/reset", {method: "POST", mode: "no-cors", headers: {"Content-Type": "text/plain"}});
  out.reset_bodyless = await attempt("/api/estop/reset", {method: "POST", mode: "no-cors"});
  out.gains_form = await attempt("/api/gains", {method: "PUT", mode: "no-cors", headers: {"Content-Type": "text/plain"}, body: '{"k_s": 150}'});
  out.gains_json = await attempt("/api/gains", {method: "PUT", headers: {"Content-Type": "application/json"}, body: '{"k_s": 150}'});
  out.read = await attempt("/api/status", {});
  return out;
}
"""



@pytest.fixture(scope="module")
def console(tmp_path_factory):
    require_chromium()
    with served_console(tmp_path_factory.mktemp("recordings")) as (rt, sec, view, api):
        with httpx.Client(base_url=api.url, headers=sec.bearer()) as http_client:
            yield rt, sec, view, api, http_client


@pytest.fixture(scope="module")
def browser(console):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture(autouse=True)
def _idle(console):
    yield
    rt, sec, _, _, c = console
    c.post("/api/control/take")
    if rt.trial is not None:
        c.post("/api/trials/current/stop")
    if rt.fault is not None:
        c.post("/api/estop/reset")
    c.put("/api/gains", json={"k_s": 100.0})
    c.post("/api/control/release")


def _open(browser, url):
    ctx = browser.new_context(viewport={"width": 1280, "height": 720})
    page = ctx.new_page()
    resp = page.goto(url)
    return ctx, page, resp


def _signed_in(browser, url):
    ctx, page, _ = _open(browser, url)
    page.get_by_text("k_s (N·m/rad)").first.wait_for(timeout=60_000)
    return ctx, page


def _press_ks(page, key="ArrowRight", n=3):
    lab = page.locator("label", has_text="k_s (N·m/rad)").first
    thumb = page.locator(f"[id='{lab.get_attribute('for')}'] [role=slider]")
    thumb.focus()
    for _ in range(n):
        thumb.press(key)


def _wait(pred, timeout=10.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


def test_without_the_token_the_view_shows_nothing(console, browser):
    _, _, view, _, _ = console
    ctx, page, resp = _open(browser, view.url + "/")
    try:
        assert resp.status == 401
        assert "URL `mipexo serve` printed" in page.content()
        assert page.get_by_role("slider").count() == 0
        # a wrong token is no better
        resp = page.goto(view.url + "/?token=guess-guess-guess-guess")
        assert resp.status == 401
    finally:
        ctx.close()


def test_a_foreign_page_can_neither_connect_to_viser_nor_change_state(console, browser, tmp_path):
    import viser

    rt, sec, view, api, c = console
    (tmp_path / "index.html").write_text("<html><body>an innocent page</body></html>")
    handler = lambda *a, **kw: http.server.SimpleHTTPRequestHandler(*a, directory=str(tmp_path), **kw)  # noqa: E731
    evil = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    ctx, page = _signed_in(browser, sec.url(view.url + "/"))  # the operator is signed in: the browser has the cookie
    try:
        assert c.post("/api/estop", json={"reason": "latched before the attack"}).status_code == 200
        ev_page = ctx.new_page()
        ev_page.goto(f"http://127.0.0.1:{evil.server_address[1]}/")
        got = ev_page.evaluate(EVIL_JS, [view.port, api.port, f"viser-v{viser.__version__}"])
        assert got["ws"] == "refused", got
        assert got["gains_json"] == "blocked"  # no CORS for a foreign origin: the preflight fails
        assert got["read"] == "blocked"
        time.sleep(0.3)
        assert rt.fault == "estop"  # the cross-origin reset did not go through
        assert rt.gains.current.k_s == 100.0
        assert not any(e.kind == "gain" for e in list(rt.events)[-5:])
        # the operator's own page still works
        _press_ks(page)
        assert _wait(lambda: rt.gains.current.k_s > 100.0)
    finally:
        ctx.close()
        evil.shutdown()


def test_rebinding_host_is_refused_on_the_view(console):
    import websockets.sync.client as wsc
    from websockets.exceptions import InvalidStatus

    _, sec, view, _, _ = console
    cookie = {"Cookie": f"{sec.cookie_name}={sec.tokens.operator}"}
    r = httpx.get(view.url + "/", headers={**cookie, "Host": "rebind.evil.example:%d" % view.port})
    assert r.status_code == 403 and "DNS rebinding" in r.text
    assert httpx.get(view.url + "/", headers=cookie).status_code == 200
    for headers, status in (({**cookie, "Host": "rebind.evil.example"}, 403), ({**cookie, "Origin": "http://evil.example"}, 403), ({}, 401)):
        with pytest.raises(InvalidStatus) as exc:
            wsc.connect(f"ws://127.0.0.1:{view.port}", additional_headers=headers, open_timeout=5).close()
        assert exc.value.response.status_code == status, headers


def test_observer_can_estop_but_not_change_gains_reset_or_start(console, browser):
    rt, sec, view, _, c = console
    from console.security import Role

    ctx, page = _signed_in(browser, sec.url(view.url + "/", Role.OBSERVER))
    try:
        refused_before = view.gate.refused
        _press_ks(page)
        assert _wait(lambda: view.gate.refused > refused_before)
        time.sleep(0.5)
        assert rt.gains.current.k_s == 100.0
        page.get_by_text("an observer may not use").first.wait_for(timeout=10_000)  # said to that client
        page.get_by_role("button", name="Start trial", exact=True).click()
        time.sleep(0.5)
        assert rt.trial is None
        page.get_by_role("button", name="E-stop", exact=True).click()
        assert _wait(lambda: rt.fault == "estop")
        ev = [e for e in rt.events if e.kind == "fault"][-1]
        assert ev.who["role"] == "observer" and ev.who["agent"].startswith("viser:")
        page.get_by_role("button", name="Reset e-stop", exact=True).click()
        time.sleep(0.5)
        assert rt.fault == "estop"  # still latched
    finally:
        ctx.close()


def test_taking_over_control_is_explicit_and_logged(console, browser):
    rt, sec, view, _, c = console
    script = {"X-Mipexo-Client": "bench-script"}
    assert c.post("/api/control/take", headers=script).status_code == 200
    ctx, page = _signed_in(browser, sec.url(view.url + "/"))
    try:
        _press_ks(page)
        page.get_by_text("control is held by operator bench-script@127.0.0.1").first.wait_for(timeout=10_000)
        assert rt.gains.current.k_s == 100.0
        page.get_by_role("button", name="Take control", exact=True).click()
        assert _wait(lambda: (sec.lease.holder is not None and sec.lease.holder.agent.startswith("viser:")))
        ev = [e for e in rt.events if e.kind == "control"][-1]
        assert "taken over" in ev.text and "bench-script@127.0.0.1" in ev.text and ev.who["agent"].startswith("viser:")
        page.get_by_text("control taken over by operator 127.0.0.1").first.wait_for(timeout=10_000)  # a notification to every client
        page.get_by_text("operator 127.0.0.1 (viser:").first.wait_for(timeout=10_000)  # the status line
        _press_ks(page)
        assert _wait(lambda: rt.gains.current.k_s > 100.0)
        assert c.put("/api/gains", json={"k_s": 90.0}, headers=script).status_code == 409
    finally:
        ctx.close()
