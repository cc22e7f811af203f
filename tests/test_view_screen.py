"""The operator's screen at laptop and tablet sizes, in the real browser (Playwright + Debian Chromium).

The E-stop is on screen when the page opens (1280x720, 1366x768, a 768x1024
tablet); a latched fault shows a red panel-wide banner with the reason in words
and the one action that clears it, confirmed once; a large slider change asks
first; idle plots are empty (no previous trial frozen on a new browser).
Screenshots are checked by their pixels, not by eye.
"""

from __future__ import annotations

import io
import time

import httpx
import pytest

from _served import ARGS, CHROMIUM, require_chromium, served_console

pytestmark = pytest.mark.browser




@pytest.fixture(scope="module")
def console(tmp_path_factory):
    require_chromium()
    with served_console(tmp_path_factory.mktemp("recordings")) as (rt, sec, view, api):
        with httpx.Client(base_url=api.url, headers=sec.bearer()) as c:
            yield rt, sec, view, c


@pytest.fixture(scope="module")
def browser(console):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        yield b
        b.close()


def _page(browser, console, width, height):
    _, sec, view, _ = console
    ctx = browser.new_context(viewport={"width": width, "height": height})
    page = ctx.new_page()
    page.goto(sec.url(view.url + "/"))
    page.get_by_role("button", name="E-stop", exact=True).wait_for(timeout=60_000)
    return ctx, page


def _red_fraction(png: bytes) -> float:
    from PIL import Image

    im = Image.open(io.BytesIO(png)).convert("RGB")
    px = list(im.getdata())
    return sum(1 for r, g, b in px if r > 150 and g < 90 and b < 90) / max(1, len(px))


def _idle(rt, c) -> None:
    """No trial, no latch (on a loaded 2-core machine the engine may have latched heartbeat_lost meanwhile)."""
    if rt.trial is not None:
        c.post("/api/trials/current/stop")
    if rt.fault is not None:
        assert c.post("/api/estop/reset").status_code == 200


def _wait(pred, timeout=10.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


@pytest.mark.parametrize("size", [(1280, 720), (1366, 768), (768, 1024)])
def test_estop_is_on_screen_when_the_page_opens(browser, console, size):
    w, h = size
    ctx, page = _page(browser, console, w, h)
    try:
        btn = page.get_by_role("button", name="E-stop", exact=True)
        box = btn.bounding_box()
        assert box is not None and box["y"] >= 0 and box["y"] + box["height"] <= h and box["x"] >= 0 and box["x"] + box["width"] <= w, box
        # the red button itself, drawn on screen (re-measured: the panel may still be laying out)
        assert _wait(lambda: _red_fraction(page.screenshot(clip=btn.bounding_box())) > 0.5), btn.bounding_box()
    finally:
        ctx.close()


def test_latched_fault_banner_and_the_confirmed_clearing_action(browser, console):
    rt, _, view, c = console
    ctx, page = _page(browser, console, 1280, 720)
    try:
        _idle(rt, c)
        r = c.post("/api/trials", json={"controller": "mip"})
        assert r.status_code == 201, r.text
        assert c.post("/api/estop", json={"reason": "test"}).status_code == 200
        banner = page.get_by_role("alert").filter(has_text="FAULT LATCHED")
        banner.wait_for(timeout=10_000)
        text = banner.inner_text()
        assert "the E-stop was pressed" in text and "Stop the trial and reset" in text
        box = banner.bounding_box()
        panel = page.get_by_role("button", name="E-stop", exact=True).bounding_box()
        assert box["y"] + box["height"] <= 720  # under the E-stop, above the fold
        assert box["width"] >= 0.95 * panel["width"]  # as wide as the panel
        assert _red_fraction(page.screenshot(clip=box)) > 0.5
        clear = page.get_by_role("button", name="Stop trial and reset", exact=True)
        clear.click()
        page.get_by_text("again within").first.wait_for(timeout=10_000)  # asks once
        assert rt.fault == "estop" and rt.trial is not None  # nothing done yet
        clear.click()
        assert _wait(lambda: rt.fault is None and rt.trial is None)
        banner.wait_for(state="hidden", timeout=10_000)
    finally:
        if rt.trial is not None:
            c.post("/api/trials/current/stop")
        if rt.fault is not None:
            c.post("/api/estop/reset")
        ctx.close()


def test_a_large_gain_change_asks_first(browser, console):
    rt, _, view, c = console
    ctx, page = _page(browser, console, 1280, 720)
    try:
        lab = page.locator("label", has_text="k_s (N·m/rad)").first
        thumb = page.locator(f"[id='{lab.get_attribute('for')}'] [role=slider]")
        thumb.focus()
        thumb.press("End")  # 100 -> the top of the range in one move
        page.get_by_text("is a large change").first.wait_for(timeout=10_000)
        time.sleep(0.5)
        assert rt.gains.current.k_s == 100.0
        assert thumb.get_attribute("aria-valuenow") == "100"  # undone in the page too
        thumb.press("End")  # the same move again: confirmed
        assert _wait(lambda: rt.gains.current.k_s > 900.0)
        top = rt.gains.current.k_s
        thumb.press("ArrowLeft")  # a small step needs no confirmation
        assert _wait(lambda: rt.gains.current.k_s < top)
    finally:
        c.put("/api/gains", json={"k_s": 100.0})
        ctx.close()


def test_idle_plots_are_empty_and_a_trial_plots_only_itself(console):
    rt, _, view, c = console
    _idle(rt, c)
    assert _wait(lambda: len(view.angle_plot.data[0]) == 0)  # idle: nothing frozen from before
    r = c.post("/api/trials", json={"controller": "mip"})
    assert r.status_code == 201
    number = r.json()["number"]
    try:
        assert _wait(lambda: len(view.angle_plot.data[0]) > 20)
        t0 = float(view.angle_plot.data[0][0])
        h = rt.history.last(rt.history.n)
        assert t0 >= float(h[h["trial"] == number]["t"][0])  # no sample of an earlier trial
        st = c.get("/api/status").json()
        assert isinstance(st["tau_cmd"], float)
    finally:
        c.post("/api/trials/current/stop")
    assert _wait(lambda: len(view.angle_plot.data[0]) == 0)
