"""Schemathesis against the live app (real runtime, simulated plant): no 5xx, no contract failure.

Every operation of the OpenAPI is called with generated valid and invalid
requests, authenticated as the operator; each response must be documented
(status code, content type, schema) and a server error is a failure.  The
trial catalogue's operations are included (attached as `mipexo serve` does).  Bounded
(``max_examples`` per operation) so the suite stays quick.
"""

from __future__ import annotations

import re

import pytest
import schemathesis
from hypothesis import HealthCheck, settings

from console.live.runtime import Runtime
from console.security import Security
from console.web.api import create_app

MAX_EXAMPLES = 12


@pytest.fixture(scope="module")
def contract(tmp_path_factory):
    from console.catalog import attach

    rt = Runtime(recordings=tmp_path_factory.mktemp("recordings")).start()
    link = attach(rt)  # as `mipexo serve` does: the catalogue's routes answer too
    # schemathesis' ASGI client sends Host: testserver; let the console accept that name like a proxy's
    sec = Security.create(ports=(8000,), allow_origins=("http://testserver",))
    app = create_app(rt, security=sec)
    app.state.catalog = link
    yield schemathesis.openapi.from_asgi("/openapi.json", app), sec
    link.close()
    rt.close()


@pytest.fixture(scope="module")
def api_schema(contract):
    return contract[0]


schema = schemathesis.pytest.from_fixture("api_schema")


@schema.parametrize()
@settings(max_examples=MAX_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_contract(case, contract):
    _, sec = contract
    case.call_and_validate(headers=sec.bearer())


# -- API hygiene, by hand --------------------------------------------------------------
@pytest.fixture(scope="module")
def client(contract):
    from fastapi.testclient import TestClient

    schema, sec = contract
    with TestClient(schema.app, base_url="http://127.0.0.1:8000", headers=sec.bearer()) as c:
        yield c


@pytest.mark.parametrize(
    "path,body,field,words",
    [
        ("/api/record", {"on": 0}, "on", "valid boolean"),
        ("/api/record", {"on": "true"}, "on", "valid boolean"),
        ("/api/gains", {"k_s": "100"}, "k_s", "a finite number in"),
        ("/api/gains", {"k_s": True}, "k_s", "a finite number in"),
        ("/api/gains", {"learn_gain": 5e-324}, "learn_gain", "subnormals are refused"),
        ("/api/gains", {"k_s": 1e300}, "k_s", "a finite number in"),
        ("/api/sim", {"k_c": 1e-310}, "k_c", "subnormals are refused"),
    ],
)
def test_strict_types_and_absurd_values_name_the_field_and_range(client, path, body, field, words):
    r = client.put(path, json=body)
    assert r.status_code == 422, r.text
    err = r.json()["detail"][0]
    assert err["loc"][-1] == field and words in err["msg"], err


def test_every_returned_status_is_documented(client):
    api = client.get("/openapi.json").json()
    put_gains = api["paths"]["/api/gains"]["put"]["responses"]
    assert {"200", "400", "401", "403", "409", "415", "422", "503"} <= set(put_gains)
    assert {"201", "409", "401", "403"} <= set(api["paths"]["/api/trials"]["post"]["responses"])
    assert "404" in api["paths"]["/api/trials/current"]["get"]["responses"]
    estop = api["paths"]["/api/estop"]["post"]["responses"]
    assert "409" not in estop and "401" in estop  # the E-stop needs a token, never the lease


def test_allow_header_lists_every_method_of_the_path(client):
    r = client.request("DELETE", "/api/gains")
    assert r.status_code == 405 and r.headers["allow"] == "GET, PUT"
    r = client.request("PATCH", "/api/sim")
    assert r.status_code == 405 and r.headers["allow"] == "GET, PUT"


def test_docs_and_redoc_are_served_from_local_assets(client):
    for page, assets in (("/docs", ("swagger-ui-bundle.js", "swagger-ui.css")), ("/redoc", ("redoc.standalone.js",))):
        html = client.get(page).text
        srcs = re.findall(r'(?:src|href)="([^"]+)"', html) + re.findall(r"url: '([^']+)'", html)
        assert srcs and all(s.startswith("/") for s in srcs), srcs  # nothing from another host (no CDN)
        for a in assets:
            url = f"/static/docs/{a}"
            assert url in html
            r = client.get(url)
            assert r.status_code == 200 and len(r.content) > 50_000
