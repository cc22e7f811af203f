"""The wheel check's ``mipexo serve`` smoke: start the console, run a short trial of each leg through the API, stop it.

Run with the Python of the venv the wheel is installed in, from outside the
source tree: ``python smoke_serve.py MIPEXO_EXECUTABLE``.  Exits non-zero (with
the console's output) on any failure.
"""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


TOKEN: list[str] = []  # the operator's token, read from the URL serve prints (as a user would)


def _call(url: str, method: str = "GET", body: dict | None = None) -> dict:
    data = None if body is None else json.dumps(body).encode()
    headers = {"Content-Type": "application/json", **({"Authorization": f"Bearer {TOKEN[0]}"} if TOKEN else {})}
    req = urllib.request.Request(url, data=data, method=method, headers=headers)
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
    out: list[str] = []

    def _read() -> None:  # the console's output, kept for the failure report; the view URL carries the token
        for line in proc.stdout:
            out.append(line)
            m = re.search(r"view \(viser\):\s+\S+\?token=([A-Za-z0-9_-]+)", line)
            if m and not TOKEN:
                TOKEN.append(m.group(1))

    threading.Thread(target=_read, daemon=True).start()
    try:
        deadline = time.monotonic() + 90
        while not TOKEN:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("serve printed no view URL with a token")
            time.sleep(0.2)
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
        time.sleep(0.5)
        print(f"serve smoke FAILED: {exc}\n--- console output ---\n{''.join(out)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
