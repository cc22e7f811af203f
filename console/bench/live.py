"""``mipexo bench --live``: the live engine with the whole console and one headless browser attached.

What runs: the engine process at ``--rate`` (default 1 kHz) on the rig-like
simulated plant with MIP, the console (runtime, recorder writing the .rrd,
viser view, FastAPI on uvicorn), one headless Chromium showing the viser page,
and one WebSocket client on ``/api/telemetry`` (50 Hz).  Every
``slider_every`` seconds the browser moves the k_s slider (keyboard on the
slider thumb).

What it measures (all clocks CLOCK_MONOTONIC on one host):

* achieved rate: engine ticks of the trial / wall time of the trial;
* period error (wake-up lateness) p50 / p99 / p99.9 / max, overruns and
  skipped deadlines, from the engine's own histogram;
* slider -> engine: key press on the slider thumb in the page (``Date.now()``
  at the dispatch) -> first engine tick that uses the new gain (the slider's
  handler, viser's websocket, the GUI callback, the gain store, the command
  pipe, the control thread); also the console-only part (store -> engine
  tick) and, separately, how long Playwright's own call into the page took;
* engine -> WebSocket: tick written into the ring -> JSON message received
  by the client;
* recording coverage: ticks in the .rrd / engine ticks, and ticks lost.

Used by the lead's ``console.commands.bench`` through :func:`run_live`.
"""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import socket
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from backend.realtime import percentile_from_hist

__all__ = ["run_live", "format_live", "CHROMIUM_ARGS"]

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


# A key press on the k_s slider thumb, dispatched inside the page (through the slider's own
# React handler and viser's websocket); returns the page's Date.now() at the press.
_PRESS_JS = """([sid, key]) => {
  const th = document.querySelector(`[id='${sid}'] [role=slider]`);
  th.focus();
  const t = Date.now();
  th.dispatchEvent(new KeyboardEvent('keydown', {key, code: key, bubbles: true}));
  th.dispatchEvent(new KeyboardEvent('keyup', {key, code: key, bubbles: true}));
  return t;
}"""


def _renice_browser(profile: str, nice: int) -> int:
    """Set the niceness of the Chromium processes of ``profile`` (and their children); returns how many.

    Chromium raises its own browser and GPU processes to nice -8; on a small
    host without a GPU its software rasteriser then outranks the console.
    """
    pids = set()
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if profile in cmd or ("chrom" in cmd and any(str(p) in _ppid_chain(int(d)) for p in pids)):
            pids.add(int(d))
    # children (renderer, GPU, utility processes) do not all carry the profile path
    for d in os.listdir("/proc"):
        if d.isdigit() and set(_ppid_chain(int(d))) & {str(p) for p in pids}:
            pids.add(int(d))
    n = 0
    for pid in pids:
        try:
            os.setpriority(os.PRIO_PROCESS, pid, nice)
            n += 1
        except OSError:
            pass
    return n


def _ppid_chain(pid: int, depth: int = 6) -> list[str]:
    out = []
    for _ in range(depth):
        try:
            with open(f"/proc/{pid}/stat") as f:
                pid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            break
        if pid <= 1:
            break
        out.append(str(pid))
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pct(x, q) -> float | None:
    return float(np.percentile(np.asarray(x), q)) if len(x) else None


class _WsClient:
    """A WebSocket client in its own thread; records engine -> client latency per sample."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.latencies: list[float] = []
        self.samples = 0
        self.events = 0
        self._stop = threading.Event()
        self.error = ""
        self.thread = threading.Thread(target=self._run, name="bench-ws", daemon=True)

    def start(self) -> "_WsClient":
        self.thread.start()
        return self

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except Exception as exc:  # reported in the result
            self.error = f"{type(exc).__name__}: {exc}"

    async def _main(self) -> None:
        import websockets

        async with websockets.connect(self.url, max_size=None) as ws:
            while not self._stop.is_set():
                try:
                    raw = await asyncio.wait_for(ws.recv(), timeout=0.5)
                except asyncio.TimeoutError:
                    continue
                now = time.monotonic()
                m = json.loads(raw)
                if m.get("type") == "sample":
                    self.samples += 1
                    self.latencies.append(now - m["mono"])
                elif m.get("type") == "event":
                    self.events += 1

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(3.0)


def run_live(args) -> dict:
    """Run the live benchmark; returns the measurements as a dict (see the module docstring).

    ``args`` needs ``duration`` (s; default 60) and ``json`` (unused here: the
    caller prints); optional ``rate`` (Hz), ``chromium`` (path), ``slider_every`` (s),
    ``recordings`` (directory; default a temporary one, removed afterwards),
    ``browser_nice`` (niceness given to the browser's processes, default 5;
    None leaves Chromium's own: it raises its GPU process to -8), ``leg`` ("1dof", the
    default, or "two-link": the HUALEX leg walking at 1 m/s), ``catalog`` (file the trial and
    every gain change in a trial catalogue, :func:`console.catalog.attach`).
    """
    from playwright.sync_api import sync_playwright

    from console.live.runtime import Runtime
    from console.security import Security
    from console.web.api import ApiServerThread, create_app
    from console.web.view import ConsoleView

    duration = float(getattr(args, "duration", None) or 60.0)
    rate = float(getattr(args, "rate", None) or 1000.0)
    chromium = getattr(args, "chromium", None) or os.environ.get("MIPEXO_CHROMIUM", "/usr/bin/chromium")
    slider_every = float(getattr(args, "slider_every", None) or 0.5)
    browser_nice = getattr(args, "browser_nice", 5)
    rec_dir = getattr(args, "recordings", None)
    leg = getattr(args, "leg", None) or "1dof"
    tmp = None
    if not rec_dir:
        tmp = tempfile.mkdtemp(prefix="mipexo-bench-")
        rec_dir = tmp
    profile = tempfile.mkdtemp(prefix="mipexo-chromium-")
    out: dict = {"duration_s": duration, "rate_set_hz": rate, "host_cpus": os.cpu_count(), "leg": leg}
    rt = Runtime(recordings=rec_dir, rate=rate, leg=leg).start()
    view = api = ws = link = None
    try:
        if getattr(args, "catalog", False):
            from console.catalog import attach

            link = attach(rt, path=Path(rec_dir) / "bench-catalog.sqlite")
        sec = Security.create()  # the console as served: tokens on, the page signs in with ?token=
        view = ConsoleView(rt, port=_free_port(), catalog=link, security=sec).start()
        app = create_app(rt, security=sec)
        app.state.catalog = link
        api = ApiServerThread(app, port=_free_port()).start()
        out["realtime"] = {"policy": rt.engine_info.get("rt"), "detail": rt.engine_info.get("rt_detail")}
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(profile, executable_path=chromium, args=CHROMIUM_ARGS, headless=True)
            page = ctx.new_page()
            t0 = time.monotonic()
            page.goto(sec.url(view.url + "/"))
            if browser_nice is not None:
                out["browser_nice"] = {"nice": browser_nice, "processes": _renice_browser(profile, browser_nice)}
            label = page.locator("label", has_text="k_s (N·m/rad)").first
            label.wait_for(timeout=60_000)
            out["browser_load_s"] = time.monotonic() - t0
            sid = label.get_attribute("for")
            ws = _WsClient(sec.url(f"ws://127.0.0.1:{api.port}/api/telemetry?rate=50")).start()
            time.sleep(1.0)  # page settled, WS connected
            trial = rt.start_trial(controller="mip", leg=leg, source="bench")
            t_start = time.monotonic()
            offset = time.time() - time.monotonic()  # epoch - CLOCK_MONOTONIC, to compare with the page's Date.now()
            presses: list[tuple[float, int]] = []  # (press time, monotonic; gain_log length before)
            cdp_rtt: list[float] = []
            k = 0
            next_press = t_start + slider_every
            while time.monotonic() - t_start < duration:
                now = time.monotonic()
                if now >= next_press:
                    n_before = len(rt.gain_log)
                    key = "ArrowRight" if (k // 5) % 2 == 0 else "ArrowLeft"
                    t_call = time.monotonic()
                    t_page = page.evaluate(_PRESS_JS, [sid, key]) / 1e3 - offset
                    cdp_rtt.append(time.monotonic() - t_call)
                    presses.append((t_page, n_before))
                    k += 1
                    next_press += slider_every
                time.sleep(0.01)
            t_end = time.monotonic()
            stats = rt.client.call("stats", timeout=5.0)
            done = rt.stop_trial(source="bench")
            time.sleep(0.3)
            ws.stop()
            ctx.close()
        # -- results ---------------------------------------------------------------
        hist = np.asarray(stats["hist"])
        ticks = int(done["ticks"] or 0)
        out["trial"] = trial["id"]
        out["ticks"] = ticks
        out["achieved_rate_hz"] = ticks / (t_end - t_start + 1e-9) if ticks else 0.0
        out["engine_rate_hz"] = stats["rate_achieved"]
        out["period_error_us"] = {
            "p50": percentile_from_hist(hist, 50) * 1e6,
            "p99": percentile_from_hist(hist, 99) * 1e6,
            "p999": percentile_from_hist(hist, 99.9) * 1e6,
            "max": stats["max_s"] * 1e6,
            "count": int(stats["count"]),
        }
        out["overruns"] = int(stats["overruns"])
        out["skipped"] = int(stats["skipped"])
        log = list(rt.gain_log)
        full, to_console = [], []
        for t_press, n_before in presses:
            later = [e for e in log[n_before:] if e[1] >= t_press - 0.002]  # page clock: 1 ms resolution
            if later:
                full.append(later[0][2] - t_press)
                to_console.append(later[0][1] - t_press)
        console_part = [e[2] - e[1] for e in log]
        out["slider_to_engine_ms"] = {
            "presses": len(presses),
            "measured": len(full),
            "p50": _pct(full, 50) and _pct(full, 50) * 1e3,
            "p99": _pct(full, 99) and _pct(full, 99) * 1e3,
            "max": (max(full) * 1e3) if full else None,
            "browser_to_console_p50": _pct(to_console, 50) and _pct(to_console, 50) * 1e3,
            "browser_to_console_p99": _pct(to_console, 99) and _pct(to_console, 99) * 1e3,
            "console_only_p50": _pct(console_part, 50) and _pct(console_part, 50) * 1e3,
            "console_only_p99": _pct(console_part, 99) and _pct(console_part, 99) * 1e3,
            "playwright_call_p50": _pct(cdp_rtt, 50) and _pct(cdp_rtt, 50) * 1e3,
            "playwright_call_p99": _pct(cdp_rtt, 99) and _pct(cdp_rtt, 99) * 1e3,
        }
        lat = ws.latencies
        out["engine_to_websocket_ms"] = {
            "samples": len(lat),
            "rate_hz": len(lat) / (t_end - t_start + 1.3),
            "p50": _pct(lat, 50) and _pct(lat, 50) * 1e3,
            "p99": _pct(lat, 99) and _pct(lat, 99) * 1e3,
            "max": (max(lat) * 1e3) if lat else None,
            "error": ws.error or None,
        }
        summ = done.get("recording_summary") or {}
        out["recording"] = {
            "ticks_kept": summ.get("ticks_kept"),
            "ticks_lost": summ.get("ticks_lost"),
            "coverage": (summ.get("ticks_kept") or 0) / ticks if ticks else None,
            "bytes": Path(summ["file"]).stat().st_size if summ.get("file") else None,
        }
        out["ring_lost"] = rt.reader.lost
        out["view_frames"] = view.frames
        out["learn_ms"] = [round(x * 1e3, 2) for x in stats.get("learn_seconds", [])][:5]
        g = {
            "rate>=995Hz": out["achieved_rate_hz"] >= 995.0 * rate / 1000.0,
            "p99<=200us": out["period_error_us"]["p99"] <= 200.0,
            "slider_p99<=50ms": (out["slider_to_engine_ms"]["p99"] or 1e9) <= 50.0,
            "ws_p99<=50ms": (out["engine_to_websocket_ms"]["p99"] or 1e9) <= 50.0,
        }
        out["goals"] = g
        if link is not None:
            link.sync(30.0)
            row = link.catalog.trial(trial["id"])
            out["catalog"] = {"status": row["status"], "gain_changes_filed": len(row["gain_changes"]), "dropped_writes": link.dropped}
        return out
    finally:
        if ws is not None:
            ws.stop()
        if api is not None:
            api.stop()
        if view is not None:
            view.close()
        rt.close()
        if link is not None:
            link.close()
        shutil.rmtree(profile, ignore_errors=True)
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)


def format_live(r: dict) -> str:
    """A human-readable summary of :func:`run_live`'s result."""
    pe, s2e, e2w, rec = r["period_error_us"], r["slider_to_engine_ms"], r["engine_to_websocket_ms"], r["recording"]
    f = lambda v, spec=".2f": "n/a" if v is None else format(v, spec)  # noqa: E731
    lines = [
        f"live bench: {r['duration_s']:g} s, {r['rate_set_hz']:g} Hz set, {r['realtime']['policy']} ({r['realtime']['detail']}), {r['host_cpus']} CPUs, console + 1 headless Chromium"
        f" (nice {r.get('browser_nice', {}).get('nice', 'as launched')}) + 1 WebSocket client",
        f"  achieved rate      {r['achieved_rate_hz']:.1f} Hz ({r['ticks']} ticks)",
        f"  period error       p50 {pe['p50']:.0f} µs, p99 {pe['p99']:.0f} µs, p99.9 {pe['p999']:.0f} µs, max {pe['max']:.0f} µs",
        f"  overruns           {r['overruns']} (skipped deadlines {r['skipped']})",
        f"  slider -> engine   p50 {f(s2e['p50'])} ms, p99 {f(s2e['p99'])} ms, max {f(s2e['max'])} ms ({s2e['measured']}/{s2e['presses']} presses); console part p99 {f(s2e['console_only_p99'])} ms; Playwright call p99 {f(s2e['playwright_call_p99'])} ms",
        f"  engine -> WS       p50 {f(e2w['p50'])} ms, p99 {f(e2w['p99'])} ms, max {f(e2w['max'])} ms ({e2w['samples']} samples, {e2w['rate_hz']:.1f} Hz)",
        f"  recording          {rec['ticks_kept']} ticks kept, {rec['ticks_lost']} lost, coverage {f(rec['coverage'], '.4%')}",
        "  goals              " + ", ".join(f"{k} {'ok' if v else 'MISSED'}" for k, v in r["goals"].items()),
    ]
    if "catalog" in r:
        c = r["catalog"]
        lines.append(f"  catalogue          trial {c['status']}, {c['gain_changes_filed']} gain changes filed, {c['dropped_writes']} writes dropped")
    return "\n".join(lines)


if __name__ == "__main__":  # python -m console.bench.live [duration] [none|nice] [1dof|two-link]
    import sys
    from types import SimpleNamespace

    nice = None if (len(sys.argv) > 2 and sys.argv[2] == "none") else 5
    leg = sys.argv[3] if len(sys.argv) > 3 else "1dof"
    res = run_live(SimpleNamespace(duration=float(sys.argv[1]) if len(sys.argv) > 1 else 60.0, json=None, browser_nice=nice, leg=leg))
    print(format_live(res))
    print(json.dumps(res, indent=1, default=str))
