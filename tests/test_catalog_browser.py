"""Browser test of the Trials page (Playwright + Debian Chromium, headless), served by the console itself:
it lists the catalogue's trials, filters them by subject and controller, sorts by a metric, saves notes,
compares two trials (overlays aligned by gait cycle, metric table) and opens one in the Rerun web viewer.
The viser view saves a gain preset from its Presets folder."""

from __future__ import annotations

import os
import shutil
import tempfile
import time

import httpx
import pytest

from tests.test_console_browser import ARGS, CHROMIUM, _free_port

pytestmark = pytest.mark.browser


HTTP = httpx.Client()
"""The API client of the tests: the console fixture gives it the operator's Bearer token."""


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    if not os.path.exists(CHROMIUM):
        msg = f"no Chromium at {CHROMIUM} (Debian: apt-get install chromium; .ci/run installs it)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    from console.web.api import ApiServerThread, create_app
    from console.catalog import attach
    from console.live.runtime import Runtime
    from console.security import Security
    from console.web.view import ConsoleView

    sec = Security.create()
    HTTP.headers.update(sec.bearer())
    rt = Runtime(recordings=tmp_path_factory.mktemp("recordings")).start()
    link = attach(rt)
    view = ConsoleView(rt, port=_free_port(), catalog=link, security=sec).start()
    app = create_app(rt, security=sec)
    app.state.catalog = link
    api = ApiServerThread(app, port=_free_port()).start()
    ids = {}
    for code, controller in (("S01", "mip"), ("S02", "sac")):
        HTTP.post(api.url + "/api/subjects", json={"code": code}).raise_for_status()
        HTTP.post(api.url + "/api/sessions", json={"subject": code}).raise_for_status()
        ids[controller] = rt.start_trial(controller=controller, source="test")["id"]
        time.sleep(3.3)  # three gait cycles of the 1 Hz pilot
        rt.stop_trial(source="test")
    assert link.sync(30.0)
    yield rt, view, api, link, ids
    api.stop()
    view.close()
    link.close()
    rt.close()


@pytest.fixture(scope="module")
def browser(console):
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="mipexo-chromium-")
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=ARGS, headless=True)
        yield ctx
        ctx.close()
    shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="module")
def page(console, browser):
    _, view, api, _, _ = console
    pg = browser.new_page()
    pg.goto(view.security.url(api.url + "/trials"))  # ?token= once, then the cookie
    pg.locator("#trials tbody tr[data-id]").nth(1).wait_for(timeout=30_000)
    return pg


def _ids(page) -> list[str]:
    return page.locator("#trials tbody tr[data-id]").evaluate_all("rows => rows.map(r => r.dataset.id)")


def _wait_ids(page, want: list[str]) -> None:
    """Until the table shows exactly ``want`` (a filter's fetch may still be on its way)."""
    page.wait_for_function("want => JSON.stringify([...document.querySelectorAll('#trials tbody tr[data-id]')].map(r => r.dataset.id).sort()) === JSON.stringify(want)", arg=sorted(want), timeout=20_000)


def test_page_lists_and_filters(page, console):
    _, _, _, _, ids = console
    assert sorted(_ids(page)) == sorted(ids.values())
    assert page.locator(f"tr[data-id='{ids['mip']}'] td[data-key='status']").inner_text() == "done"
    page.select_option("#f-subject", "S01")
    _wait_ids(page, [ids["mip"]])
    page.select_option("#f-subject", "")
    _wait_ids(page, list(ids.values()))
    page.select_option("#f-controller", "sac")
    _wait_ids(page, [ids["sac"]])
    page.select_option("#f-controller", "")
    _wait_ids(page, list(ids.values()))
    page.fill("#f-date", time.strftime("%Y-%m-%d"))
    page.dispatch_event("#f-date", "change")
    _wait_ids(page, list(ids.values()))
    page.fill("#f-date", "2001-01-01")
    page.dispatch_event("#f-date", "change")
    _wait_ids(page, [])
    assert page.locator("#empty").is_visible()
    page.fill("#f-date", "")
    page.dispatch_event("#f-date", "change")
    _wait_ids(page, list(ids.values()))


def test_sort_by_a_metric(page, console):
    _, _, api, _, ids = console
    rows = HTTP.get(api.url + "/api/trials").json()
    by = sorted(rows, key=lambda r: r["metrics"]["tau_h_rms_steady"], reverse=True)
    page.select_option("#f-sort", "metrics.tau_h_rms_steady")
    if not page.locator("#f-desc").is_checked():
        page.locator("#f-desc").check()
    assert _ids(page) == [r["id"] for r in by]
    page.locator("#f-desc").uncheck()
    assert _ids(page) == [r["id"] for r in reversed(by)]
    page.locator("#trials th[data-key='rmse']").click()  # a header sorts by its column
    by_rmse = sorted(rows, key=lambda r: r["rmse"], reverse=page.locator("#f-desc").is_checked())
    assert _ids(page) == [r["id"] for r in by_rmse]


def test_notes_and_files(page, console):
    _, _, api, _, ids = console
    page.locator(f"tr[data-id='{ids['sac']}'] td[data-key='id']").click()
    page.locator("#detail").wait_for(state="visible")
    page.locator("#d-plot-angle svg path[data-label='θ (exoskeleton)']").wait_for(timeout=20_000)
    page.fill("#d-notes", "pilot tired after this one")
    page.click("#d-notes-save")
    page.wait_for_function("() => document.getElementById('d-notes-msg').textContent === 'saved'")
    assert HTTP.get(api.url + f"/api/trials/{ids['sac']}").json()["notes"] == "pilot tired after this one"
    assert page.locator(f"tr[data-id='{ids['sac']}'] td[data-key='notes']").inner_text() == "pilot tired after this one"
    href = page.locator("#d-files a").first.get_attribute("href")
    assert HTTP.get(api.url + href).content[:4] == b"RRF2"


def test_compare_two_trials(page, console):
    _, _, api, _, ids = console
    for tid in ids.values():
        page.locator(f"tr[data-id='{tid}'] input.pick").check()
    page.click("#compare-btn")
    page.locator("#compare").wait_for(state="visible")
    page.locator("#c-plot-angle svg path[data-label='B θ']").wait_for(timeout=20_000)
    for label in ("A θ", "A θ_h", "B θ", "B θ_h"):
        d = page.locator(f"#c-plot-angle svg path[data-label='{label}']").get_attribute("d")
        assert d.count("L") >= 90, label  # 101 phase points
    assert page.locator("#c-plot-tau svg path[data-label='A τ_h']").count() == 1
    a, b = (HTTP.get(api.url + f"/api/trials/{x}").json() for x in page.evaluate("selected"))
    cells = page.locator("#c-metrics tr[data-metric='rmse'] td").all_inner_texts()
    assert [float(c) for c in cells[:2]] == [pytest.approx(a["rmse"], rel=1e-3), pytest.approx(b["rmse"], rel=1e-3)]
    assert float(cells[2]) == pytest.approx(b["rmse"] / a["rmse"], rel=1e-3)
    assert page.locator("#c-cycle option").count() >= 3  # mean + each cycle
    page.select_option("#c-cycle", "1")
    page.locator("#c-plot-angle svg path[data-label='A θ']").wait_for()


def test_open_in_rerun_web_viewer(page, console, browser):
    _, _, _, link, ids = console
    page.locator(f"tr[data-id='{ids['mip']}'] td[data-key='id']").click()
    page.locator("#d-open-rerun").wait_for(state="visible")
    with browser.expect_page(timeout=60_000) as popup_info:
        page.click("#d-open-rerun")
    popup = popup_info.value
    url = page.locator("#d-rerun-link").get_attribute("href")
    assert url.startswith("http://127.0.0.1:") and "rerun%2Bhttp://127.0.0.1:" in url and popup.url == url
    assert str(link.viewer.file).endswith(f"{ids['mip']}.rrd")
    r = HTTP.get(url, timeout=10.0)
    assert r.status_code == 200 and "rerun" in r.text.lower()
    popup.close()
    link.viewer.stop()


def test_page_adds_a_subject_and_starts_a_session(page, console):
    _, _, api, link, _ = console
    page.fill("#s-code", "S03")
    page.click("#s-add")
    page.wait_for_function("() => document.getElementById('s-msg').textContent === 'subject added'")
    assert page.locator("#s-subject").input_value() == "S03"
    page.fill("#s-operator", "op1")
    page.click("#s-start")
    page.wait_for_function("() => document.getElementById('active-session').textContent.includes('S03')")
    s = HTTP.get(api.url + f"/api/sessions/{link.active_session}").json()
    assert s["subject"] == "S03" and s["operator"] == "op1"
    assert "S03" in page.locator("#f-subject").inner_text()


def test_view_saves_a_gain_preset(console, browser):
    rt, view, api, link, _ = console
    pg = browser.new_page()
    pg.goto(view.security.url(view.url + "/"))
    pg.get_by_text("Save gains as preset").first.wait_for(timeout=60_000)
    box = pg.locator("xpath=//label[text()='Preset name']/ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input")
    box.fill("from-view")
    box.press("Enter")
    time.sleep(0.5)
    pg.get_by_role("button", name="Save gains as preset").click()
    deadline = time.time() + 10
    names = []
    while time.time() < deadline and "from-view" not in names:
        names = [p["name"] for p in HTTP.get(api.url + "/api/presets").json()]
        time.sleep(0.1)
    assert "from-view" in names
    p = HTTP.get(api.url + "/api/presets/from-view").json()
    assert p["gains"] == rt.gains.current.to_dict() and p["source"] == "viser" and p["subject"] == link.catalog.session(link.active_session)["subject"]
    pg.get_by_text("predictor").first.wait_for(timeout=10_000)
    pg.close()
