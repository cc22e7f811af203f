"""The wheel check's ``mipexo serve`` smoke: start the console, run a short trial of each leg through the API, stop it.

Run with the Python of the venv the wheel is installed in, from outside the
source tree: ``python smoke_serve.py MIPEXO_EXECUTABLE``.  Exits non-zero (with
the console's output) on any failure.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _call(url: str, method: str = "GET", body: dict | None = None) -> dict:
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method, headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return json.loads(r.read())
    except urllib.error.HTTPError as exc:
        raise RuntimeError(f"{method} {url}: HTTP {exc.code}: {exc.read().decode(errors='replace')}") from None


def main(exe: str) -> int:
    api, view = _port(), _port()
    rec = Path(tempfile.mkdtemp(prefix="mipexo-smoke-"))
    proc = subprocess.Popen([exe, "serve", "--api-port", str(api), "--viser-port", str(view), "--recordings", str(rec)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    base = f"http://127.0.0.1:{api}/api"
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                st = _call(f"{base}/status")
                if st["engine_alive"]:
                    break
            except OSError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("the console did not come up")
            time.sleep(0.5)
        for leg in ("1dof", "two-link", "bilateral"):
            t = _call(f"{base}/trials", "POST", {"leg": leg})
            time.sleep(1.5)
            st = _call(f"{base}/status")
            assert st["fault"] is None and st["leg"] == leg, st
            done = _call(f"{base}/trials/current/stop", "POST")
            summ = done["recording_summary"]
            assert done["ticks"] > 500 and summ["ticks_kept"] == done["ticks"], done
            assert Path(summ["file"]).is_file(), summ
            print(f"serve smoke: {leg} trial {t['id']}: {done['ticks']} ticks recorded")
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(30)
        if rc not in (0, 130):  # 130: the shell's code for a Ctrl-C, after the graceful shutdown
            raise RuntimeError(f"mipexo serve exited with {rc}")
        print(f"serve smoke: stopped by Ctrl-C (exit {rc})")
        return 0
    except Exception as exc:
        if proc.poll() is None:
            proc.kill()
        print(f"serve smoke FAILED: {exc}\n--- console output ---\n{proc.stdout.read()}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
