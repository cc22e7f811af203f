"""Security contract of the API: tokens on every door, roles, Host/Origin, simple requests, the control lease.

One real runtime (engine process, simulated plant) behind the real app; the
requests are the ones an attacker's page or a careless script would send.
"""

from __future__ import annotations

import json
import subprocess
import time

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from console.web.api import create_app
from console.live.runtime import Runtime
from console.security import (
    ROUTE_RULES,
    Need,
    Role,
    Security,
    need_for,
)

BASE = "http://127.0.0.1:8000"
OWN = "http://127.0.0.1:8000"
EVIL = "http://evil.example"


@pytest.fixture(scope="module")
def rt(tmp_path_factory):
    runtime = Runtime(recordings=tmp_path_factory.mktemp("recordings")).start()
    yield runtime
    runtime.close()


@pytest.fixture(scope="module")
def sec():
    return Security.create(ports=(8000,))


@pytest.fixture(scope="module")
def app(rt, sec):
    return create_app(rt, security=sec)


@pytest.fixture
def anon(app):
    with TestClient(app, base_url=BASE) as c:
        yield c


@pytest.fixture
def op(app, sec):
    with TestClient(app, base_url=BASE, headers=sec.bearer()) as c:
        yield c


@pytest.fixture
def obs(app, sec):
    with TestClient(app, base_url=BASE, headers=sec.bearer(Role.OBSERVER)) as c:
        yield c


@pytest.fixture(autouse=True)
def _idle(app, sec, rt):
    """Each test starts idle: no trial, no fault, control free, default gains."""
    yield
    with TestClient(app, base_url=BASE, headers=sec.bearer()) as c:
        c.post("/api/control/take")
        if rt.trial is not None:
            c.post("/api/trials/current/stop")
        if rt.fault is not None:
            c.post("/api/estop/reset")
        c.put("/api/gains", json={"k_s": 100.0})
        c.post("/api/control/release")


WRITES = [
    ("post", "/api/trials", {"controller": "mip"}),
    ("post", "/api/trials/current/stop", None),
    ("put", "/api/gains", {"k_s": 120.0}),
    ("put", "/api/sim", {"k_c": 400.0}),
    ("put", "/api/controller", {"controller": "sac"}),
    ("put", "/api/record", {"on": False}),
    ("post", "/api/marks", {"note": "x"}),
    ("post", "/api/estop/reset", None),
    ("post", "/api/estop", None),
    ("post", "/api/control/take", None),
]


def _call(c, method, path, body, **kw):
    return getattr(c, method)(path, **({"json": body} if body is not None else {}), **kw)


# -- the table ------------------------------------------------------------------------
def test_every_route_of_the_app_is_in_the_table(app):
    """Every state-changing route needs the lease except the E-stop (anyone) and taking control (an operator)."""
    routes = set()
    for path, ops in app.openapi()["paths"].items():
        routes.update((m.upper(), path) for m in ops)
    for r in app.routes:
        inner = getattr(r, "original_router", None)
        if type(r).__name__ == "Mount":  # the docs' static files: GET only, public (rule /static/docs/*)
            assert need_for("GET", r.path + "/swagger-ui.css") is Need.PUBLIC
            continue
        for rr, prefix in ([(x, "/api") for x in inner.routes] if inner is not None else [(r, "")]):
            routes.update((m, prefix + rr.path) for m in (getattr(rr, "methods", None) or {"WS"}))
    assert ("WS", "/api/telemetry") in routes and ("POST", "/api/estop/reset") in routes
    for m, path in sorted(routes):
        need = need_for(m, path)
        if path in ("/docs", "/redoc", "/openapi.json", "/docs/oauth2-redirect", "/"):
            assert need is Need.PUBLIC, path
        elif m in ("GET", "HEAD", "WS"):
            assert need is Need.OBSERVER, (m, path)
        elif path == "/api/estop":
            assert need is Need.OBSERVER
        elif path.startswith("/api/control/"):
            assert need is Need.OPERATOR
        else:
            assert need is Need.CONTROL, (m, path)
    seen = len(routes)
    assert seen >= 20
    assert need_for("DELETE", "/api/new-thing") is Need.CONTROL  # fail closed
    assert need_for("POST", "/somewhere") is Need.CONTROL
    assert ROUTE_RULES[-1].need is Need.CONTROL


# -- authentication --------------------------------------------------------------------------
@pytest.mark.parametrize("method,path,body", WRITES)
def test_without_token_every_write_is_401(anon, rt, method, path, body):
    before = (rt.gains.current.k_s, rt.fault, rt.trial)
    r = _call(anon, method, path, body)
    assert r.status_code == 401, r.text
    assert r.headers["www-authenticate"].startswith("Bearer")
    assert (rt.gains.current.k_s, rt.fault, rt.trial) == before


def test_without_token_reads_and_telemetry_are_refused(anon):
    for path in ("/api/status", "/api/gains", "/api/events", "/api/recordings", "/api/control"):
        assert anon.get(path).status_code == 401, path
    with pytest.raises(WebSocketDisconnect) as exc:
        with anon.websocket_connect("ws://127.0.0.1:8000/api/telemetry"):
            pass
    assert exc.value.code == 1008
    # a wrong token is no token
    assert anon.get("/api/status", headers={"Authorization": "Bearer not-the-token-at-all"}).status_code == 401


def test_docs_are_public_and_token_in_the_url_becomes_a_cookie(anon, sec):
    assert anon.get("/docs").status_code == 200
    assert anon.get("/openapi.json").status_code == 200
    r = anon.get("/docs?token=" + sec.tokens.operator, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/docs"  # the token leaves the address bar
    cookie = r.headers["set-cookie"]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie and cookie.startswith(sec.cookie_name + "=")
    assert anon.get("/api/status").status_code == 200  # the cookie now authenticates
    with anon.websocket_connect("ws://127.0.0.1:8000/api/telemetry", headers={"origin": OWN}) as ws:
        assert json.loads(ws.receive_text())["type"] == "hello"


def test_websocket_with_token_in_query(anon, sec):
    with anon.websocket_connect(sec.url("ws://127.0.0.1:8000/api/telemetry?rate=20", Role.OBSERVER)) as ws:
        assert json.loads(ws.receive_text())["rate"] == 20


# -- roles ------------------------------------------------------------------------------------
def test_observer_can_estop_but_not_reset_start_or_change_gains(obs, op, rt):
    assert obs.get("/api/status").status_code == 200
    assert obs.get("/api/recordings").status_code == 200
    with obs.websocket_connect("ws://127.0.0.1:8000/api/telemetry") as ws:
        assert json.loads(ws.receive_text())["type"] == "hello"
    for method, path, body in WRITES:
        if path in ("/api/estop",):
            continue
        r = _call(obs, method, path, body)
        assert r.status_code == 403, (path, r.text)
        assert "operator" in r.json()["detail"]
    assert rt.gains.current.k_s == 100.0 and rt.trial is None
    r = obs.post("/api/estop", json={"reason": "observer saw a problem"})
    assert r.status_code == 200 and rt.fault == "estop"
    ev = [e for e in op.get("/api/events").json() if e["kind"] == "fault"][-1]
    assert ev["who"]["role"] == "observer" and ev["who"]["address"] == "testclient"
    assert obs.post("/api/estop/reset").status_code == 403
    assert rt.fault == "estop"
    assert op.post("/api/estop/reset").status_code == 200 and rt.fault is None


# -- Host, Origin, simple requests ----------------------------------------------------------------
@pytest.mark.parametrize("host", ["evil.example", "evil.example:8000", "127.0.0.1:9999", "localhost.evil.example:8000", ""])
def test_rebinding_host_is_refused(op, host, rt):
    r = op.get("/api/status", headers={"host": host})
    assert r.status_code == 403 and "Host" in r.json()["detail"]
    r = op.put("/api/gains", json={"k_s": 130.0}, headers={"host": host})
    assert r.status_code == 403 and rt.gains.current.k_s == 100.0
    assert op.get("/docs", headers={"host": host}).status_code == 403


def test_own_host_names_are_accepted(op):
    for host in ("127.0.0.1:8000", "localhost:8000", "[::1]:8000"):
        assert op.get("/api/status", headers={"host": host}).status_code == 200, host


def test_cross_origin_requests_cannot_change_state(op, sec, rt, anon):
    # the curl: a body-less cross-origin POST with text/plain, now with a valid token
    for headers in (
        {"Origin": EVIL, "Content-Type": "text/plain"},
        {"Origin": EVIL},
        {"Origin": "http://127.0.0.1:9999"},  # another local server: same site, other origin
        {"Origin": "null"},
    ):
        rt.estop(source="test")
        r = op.post("/api/estop/reset", headers=headers)
        assert r.status_code == 403 and "Origin" in r.json()["detail"], headers
        assert rt.fault == "estop"
        assert op.put("/api/gains", json={"k_s": 150.0}, headers=headers).status_code == 403
        assert rt.gains.current.k_s == 100.0
        with pytest.raises(WebSocketDisconnect):
            with op.websocket_connect("ws://127.0.0.1:8000/api/telemetry", headers={"origin": headers["Origin"]}):
                pass
    # a simple content type is refused even with the right Origin and token
    r = op.post("/api/marks", content='{"note": "x"}', headers={"Origin": OWN, "Content-Type": "text/plain"})
    assert r.status_code == 415
    r = op.post("/api/marks", content="note=x", headers={"Origin": OWN, "Content-Type": "application/x-www-form-urlencoded"})
    assert r.status_code == 415
    # a cookie-authenticated write without Origin (a forged / legacy request) is refused; with its own Origin it works
    anon.cookies.set(sec.cookie_name, sec.tokens.operator)
    assert anon.post("/api/estop/reset").status_code == 403
    assert rt.fault == "estop"
    assert anon.post("/api/estop/reset", headers={"Origin": OWN}).status_code == 200
    assert rt.fault is None


def test_cors_is_closed_unless_configured(op, rt, tmp_path):
    r = op.options("/api/gains", headers={"Origin": EVIL, "Access-Control-Request-Method": "PUT"})
    assert "access-control-allow-origin" not in r.headers
    sec2 = Security.create(ports=(8000,), allow_origins=("https://proxy.lab",))
    with TestClient(create_app(rt, security=sec2), base_url=BASE) as c:
        r = c.options("/api/gains", headers={"Origin": "https://proxy.lab", "Access-Control-Request-Method": "PUT", "Access-Control-Request-Headers": "authorization,content-type"})
        assert r.status_code == 200 and r.headers["access-control-allow-origin"] == "https://proxy.lab"
        r = c.get("/api/status", headers={**sec2.bearer(), "Origin": "https://proxy.lab"})
        assert r.status_code == 200
        r = c.get("/api/status", headers={**sec2.bearer(), "Origin": EVIL})
        assert r.status_code == 403


# -- the control lease -------------------------------------------------------------------------------
def test_one_operator_holds_control_and_takeover_is_explicit_and_logged(op, rt, sec):
    a = {"X-Mipexo-Client": "alice"}
    b = {"X-Mipexo-Client": "bob"}
    assert op.get("/api/control").json()["holder"] is None
    assert op.put("/api/gains", json={"k_s": 110.0}, headers=a).status_code == 200  # a free lease is taken
    holder = op.get("/api/control").json()["holder"]
    assert holder["client"] == "alice@testclient" and holder["role"] == "operator"
    assert op.get("/api/status").json()["control"]["holder"]["client"] == "alice@testclient"
    r = op.put("/api/gains", json={"k_s": 120.0}, headers=b)
    assert r.status_code == 409 and "alice@testclient" in r.json()["detail"] and "take" in r.json()["detail"]
    assert rt.gains.current.k_s == 110.0
    # the E-stop needs no lease
    assert op.post("/api/estop", headers=b).status_code == 200
    r = op.post("/api/control/take", headers=b)
    assert r.status_code == 200 and r.json()["holder"]["client"] == "bob@testclient"
    ev = [e for e in op.get("/api/events").json() if e["kind"] == "control"][-1]
    assert "taken over" in ev["text"] and "bob@testclient" in ev["text"] and "alice@testclient" in ev["text"]
    assert ev["data"]["previous"]["client"] == "alice@testclient" and ev["who"]["client"] == "bob@testclient"
    assert op.put("/api/gains", json={"k_s": 120.0}, headers=a).status_code == 409
    assert op.post("/api/estop/reset", headers=b).status_code == 200
    assert op.post("/api/control/release", headers=b).json()["holder"] is None


def test_every_state_change_records_who_in_events_and_recording(op, rt):
    from rerun.chunk import RrdReader

    r = op.post("/api/trials", json={"controller": "mip"})
    assert r.status_code == 201, r.text
    op.put("/api/gains", json={"k_s": 140.0})
    time.sleep(0.3)
    done = op.post("/api/trials/current/stop").json()
    evs = [e for e in op.get("/api/events").json() if e["kind"] in ("trial", "gain")][-3:]
    assert [e["kind"] for e in evs] == ["trial", "gain", "trial"]
    for e in evs:
        assert e["who"] == {"role": "operator", "address": "testclient", "client": "testclient", "agent": "api"}
    path = rt.recordings / f"{done['recording']}.rrd"
    texts = []
    for ch in RrdReader(str(path)).stream():
        rb = ch.to_record_batch()
        for i, n in enumerate(rb.schema.names):
            if n.endswith("TextLog:text"):
                texts += [str(v) for v in rb.column(i).to_pylist()]
    assert any("[gain]" in t and "operator testclient (api)" in t and "k_s 100 -> 140" in t for t in texts), texts
    assert any("[trial]" in t and "operator testclient (api)" in t and "started" in t for t in texts), texts


def test_no_auth_still_checks_host_and_origin(rt):
    s = Security.create(no_auth=True, ports=(8000,))
    with TestClient(create_app(rt, security=s), base_url=BASE) as c:
        assert c.get("/api/status").status_code == 200
        assert c.get("/api/status", headers={"host": "evil.example:8000"}).status_code == 403
        assert c.post("/api/estop", headers={"Origin": EVIL}).status_code == 403
        assert c.post("/api/estop").status_code == 200
        ev = [e for e in c.get("/api/events").json() if e["kind"] == "fault"][-1]
        assert ev["who"]["role"] == "operator"


def test_tls_serves_the_api_and_the_view(rt, tmp_path):
    """--tls-cert/--tls-key: the API (uvicorn) and the view (viser's websockets server) speak TLS only."""
    import socket
    import ssl

    import httpx
    import websockets.sync.client as wsc

    from console.web.api import ApiServerThread
    from console.web.view import ConsoleView

    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1", "-keyout", str(key), "-out", str(cert)],
        check=True,
        capture_output=True,
    )

    def free() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    s = Security.create(tls_cert=str(cert), tls_key=str(key))
    view = ConsoleView(rt, port=free(), security=s).start()
    api = ApiServerThread(create_app(rt, security=s), port=free()).start()
    try:
        assert view.url.startswith("https://") and api.url.startswith("https://")
        with httpx.Client(verify=str(cert)) as c:
            assert c.get(api.url + "/api/status", headers=s.bearer(Role.OBSERVER)).status_code == 200
            r = c.get(s.url(view.url + "/"), follow_redirects=False)
            assert r.status_code == 303 and "Secure" in r.headers["set-cookie"]
            assert c.get(view.url + "/", headers={"Cookie": f"{s.cookie_name}={s.tokens.operator}"}).status_code == 200
        with pytest.raises(httpx.HTTPError):
            httpx.get(f"http://127.0.0.1:{view.port}/", timeout=3)  # no plain HTTP beside it
        ctx = ssl.create_default_context(cafile=str(cert))
        import viser

        with wsc.connect(f"wss://127.0.0.1:{view.port}", ssl=ctx, subprotocols=[f"viser-v{viser.__version__}"], additional_headers={"Cookie": f"{s.cookie_name}={s.tokens.operator}"}, open_timeout=5) as ws:
            assert ws.recv(timeout=5)  # viser's first message
    finally:
        api.stop()
        view.close()
