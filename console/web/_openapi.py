"""Every status code the routes return, documented in the OpenAPI.

The routes' own decorators give 200/201 and 422; the rest come from the doors
around them, so they are added here from the same table that decides them
(:data:`console.security.ROUTE_RULES`):

* 400: a body that is not JSON; 401 / 403: no token, the wrong role, a foreign
  Host or Origin; 409: the control lease held by another client, or a state
  conflict (a trial running, a fault latched, no trial); 404: no such trial or
  recording; 415: a "simple" content type on a state change; 503: the engine is
  not running.
"""

from __future__ import annotations

from fastapi import FastAPI

from console.security import Need, need_for

__all__ = ["document_responses"]

_ERROR = {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorDetail"}}}
_ERROR_SCHEMA = {
    "title": "ErrorDetail",
    "type": "object",
    "properties": {"detail": {"title": "Detail", "description": "what is wrong and what to change", "anyOf": [{"type": "string"}, {"type": "array", "items": {}}]}},
    "required": ["detail"],
}
_NOT_FOUND = {("get", "/api/trials/current"): "no trial is running", ("get", "/api/recordings/{rec_id}"): "no such recording"}
_CONFLICT = {
    ("post", "/api/trials"): "a trial is running, a fault is latched, or the request does not fit this console's plant or leg",
    ("post", "/api/trials/current/stop"): "no trial is running",
    ("post", "/api/estop/reset"): "a trial is running, or the engine refused the reset",
    ("put", "/api/sim"): "the console does not drive the simulated plant",
}


def document_responses(app: FastAPI) -> None:
    """Wrap ``app.openapi`` so that each operation lists the codes its doors and handlers can return."""
    base = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = base()
        comps = schema.setdefault("components", {}).setdefault("schemas", {})
        comps["ErrorDetail"] = _ERROR_SCHEMA
        rt = getattr(app.state, "runtime", None)
        trial = comps.get("TrialStart", {}).get("properties", {})
        if rt is not None and "plant" in trial:  # a trial runs on the console's own plant (any other: 422)
            trial["plant"] = {"anyOf": [{"type": "string", "enum": [rt.plant]}, {"type": "null"}], "description": trial["plant"].get("description", ""), "title": "Plant"}
        for path, ops in schema.get("paths", {}).items():
            for method, op in ops.items():
                rs = op.setdefault("responses", {})

                def add(code: int, text: str) -> None:
                    rs.setdefault(str(code), {"description": text, "content": _ERROR})

                need = need_for(method, path)
                add(403, "Host or Origin not this console's" + ("" if need is Need.PUBLIC else "; or the token's role may not do this"))
                if need is not Need.PUBLIC:
                    add(401, "no valid token (Authorization: Bearer TOKEN, or the cookie that ?token= left)")
                if path.startswith("/api/"):
                    add(503, "the engine process is not running")
                if method in ("post", "put", "patch", "delete"):
                    add(415, "a state change with a 'simple' content type (text/plain, form data): send application/json")
                    if "requestBody" in op:
                        add(400, "the body is not valid JSON")
                conflict = _CONFLICT.get((method, path))
                if need is Need.CONTROL:
                    add(409, "another client holds control (POST /api/control/take)" + (f"; or {conflict}" if conflict else ""))
                elif conflict:
                    add(409, conflict)
                if (method, path) in _NOT_FOUND:
                    add(404, _NOT_FOUND[(method, path)])
                elif "{" in path:  # a path parameter names a thing that may not exist
                    add(404, "no such " + path.rsplit("{", 1)[1].rstrip("}/").split("}")[0].replace("_", " "))
                if op.get("parameters") or "requestBody" in op:
                    rs.setdefault("422", {"description": "a field out of its range or of the wrong type (the message names the field and the allowed range)", "content": _ERROR})
        app.openapi_schema = schema
        return schema

    app.openapi = openapi
