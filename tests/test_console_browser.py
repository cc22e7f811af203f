"""Browser test: Playwright drives Debian Chromium (headless) against the viser view.

The page shows the sliders; moving the k_s slider changes ``GET /api/gains``;
the E-stop button latches the fault seen in ``/api/status``.
"""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
import time

import httpx
import pytest

pytestmark = pytest.mark.browser

CHROMIUM = os.environ.get("MIPEXO_CHROMIUM", "/usr/bin/chromium")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


HTTP = httpx.Client()
"""The API client of the tests: the console fixture gives it the operator's Bearer token."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    if not os.path.exists(CHROMIUM):
        msg = f"no Chromium at {CHROMIUM} (Debian: apt-get install chromium; .ci/run installs it)"
        if os.environ.get("CI"):  # in CI the browser test must run, not skip
            pytest.fail(msg)
        pytest.skip(msg)
    from console.web.api import ApiServerThread, create_app
    from console.live.runtime import Runtime
    from console.security import Security
    from console.web.view import ConsoleView

    sec = Security.create()
    HTTP.headers.update(sec.bearer())
    rt = Runtime(recordings=tmp_path_factory.mktemp("recordings")).start()
    view = ConsoleView(rt, port=_free_port(), security=sec).start()
    api = ApiServerThread(create_app(rt, security=sec), port=_free_port()).start()
    yield rt, view, api
    api.stop()
    view.close()
    rt.close()


@pytest.fixture(scope="module")
def page(console):
    from playwright.sync_api import sync_playwright

    _, view, _ = console
    profile = tempfile.mkdtemp(prefix="mipexo-chromium-")
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, args=ARGS, headless=True  # profile = a fresh --user-data-dir
        )
        pg = ctx.new_page()
        pg.goto(view.security.url(view.url + "/"))  # the URL `mipexo serve` prints: ?token= once, then the cookie
        pg.get_by_text("k_s (N·m/rad)").first.wait_for(timeout=60_000)
        yield pg
        ctx.close()
    shutil.rmtree(profile, ignore_errors=True)


def _slider(page, label: str):
    """The slider thumb next to ``label``."""
    lab = page.locator("label", has_text=label).first
    sid = lab.get_attribute("for")
    return page.locator(f"[id='{sid}'] [role=slider]")


def test_page_shows_sliders_and_buttons(page):
    for label in ("k_s (N·m/rad)", "k_d (N·m·s/rad)", "α", "λ", "k_c (N·m/rad)", "model error", "pilot amplitude (rad)"):
        assert page.locator("label", has_text=label).count() >= 1, label
    assert page.get_by_role("slider").count() >= 9
    for name in ("Start trial", "Stop trial", "E-stop", "Reset e-stop", "Mark event"):
        assert page.get_by_role("button", name=name, exact=True).count() == 1, name


def test_moving_ks_slider_changes_api_gains(page, console):
    rt, _, api = console
    before = HTTP.get(api.url + "/api/gains").json()["k_s"]
    thumb = _slider(page, "k_s (N·m/rad)")
    assert thumb.get_attribute("aria-valuenow") == f"{before:g}"
    thumb.focus()
    for _ in range(5):
        thumb.press("ArrowRight")
    deadline = time.time() + 10
    got = before
    while time.time() < deadline:
        got = HTTP.get(api.url + "/api/gains").json()["k_s"]
        if got != before:
            break
        time.sleep(0.05)
    assert got > before
    # the change is logged with its source, and the engine has it
    ev = [e for e in HTTP.get(api.url + "/api/events").json() if e["kind"] == "gain"][-1]
    assert ev["source"] == "slider" and "k_s" in ev["text"]
    deadline = time.time() + 5
    while time.time() < deadline and rt.engine_status()["k_s"] != got:
        time.sleep(0.05)
    assert rt.engine_status()["k_s"] == got
    # an API change moves the slider in the page (one store, every client agrees)
    HTTP.put(api.url + "/api/gains", json={"k_s": 250.0}).raise_for_status()
    page.wait_for_function(
        "sid => document.querySelector(`[id='${sid}'] [role=slider]`).getAttribute('aria-valuenow') === '250'",
        arg=page.locator("label", has_text="k_s (N·m/rad)").first.get_attribute("for"),
        timeout=10_000,
    )


def test_estop_button_latches_fault(page, console):
    _, _, api = console
    assert HTTP.get(api.url + "/api/status").json()["fault"] is None
    r = HTTP.post(api.url + "/api/trials", json={"controller": "mip"})
    assert r.status_code == 201, r.text
    try:
        page.get_by_role("button", name="E-stop", exact=True).click()
        deadline = time.time() + 10
        fault = None
        while time.time() < deadline:
            fault = HTTP.get(api.url + "/api/status").json()["fault"]
            if fault:
                break
            time.sleep(0.05)
        assert fault == "estop"
        time.sleep(0.3)
        assert HTTP.get(api.url + "/api/status").json()["fault"] == "estop"  # latched
        try:
            page.get_by_text("ESTOP (latched)").first.wait_for(timeout=10_000)  # shown in the page
        except Exception:
            print(page.locator("body").inner_text()[:1500])
            raise
    finally:
        HTTP.post(api.url + "/api/trials/current/stop")
    page.get_by_role("button", name="Reset e-stop", exact=True).click()
    deadline = time.time() + 10
    while time.time() < deadline and HTTP.get(api.url + "/api/status").json()["fault"] is not None:
        time.sleep(0.05)
    assert HTTP.get(api.url + "/api/status").json()["fault"] is None


def test_two_link_trial_shows_walking_controls_and_speed_slider_moves_the_pilot(page, console):
    """A two-link trial swaps in the two-link leg: walking folder, gait readout, per-joint plots;
    the walking-speed slider changes ``GET /api/sim`` and the pilot's speed in the engine."""
    rt, _, api = console
    r = HTTP.post(api.url + "/api/trials", json={"leg": "two-link", "controller": "mip", "speed": 1.0})
    assert r.status_code == 201, r.text
    try:
        page.get_by_text("walking speed (m/s)").first.wait_for(timeout=20_000)
        page.get_by_text("% of the cycle from heel strike").first.wait_for(timeout=20_000)
        assert page.get_by_text("knee flexion (rad)").count() >= 1
        thumb = _slider(page, "walking speed (m/s)")
        thumb.focus()
        for _ in range(2):
            thumb.press("ArrowLeft")
        deadline = time.time() + 10
        got = 1.0
        while time.time() < deadline:
            got = HTTP.get(api.url + "/api/sim").json()["speed"]
            if got != 1.0:
                break
            time.sleep(0.05)
        assert got == pytest.approx(0.9)
        ev = [e for e in HTTP.get(api.url + "/api/events").json() if e["kind"] == "sim"][-1]
        assert ev["source"] == "slider" and "speed" in ev["text"]
        deadline = time.time() + 5
        while time.time() < deadline and rt.history.last(1)["speed"][0] != got:
            time.sleep(0.05)
        assert rt.history.last(1)["speed"][0] == pytest.approx(got)  # the engine's pilot walks at it
    finally:
        HTTP.post(api.url + "/api/trials/current/stop")
        HTTP.put(api.url + "/api/sim", json={"speed": 1.0})
