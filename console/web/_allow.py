"""405 answers whose ``Allow`` lists every method of the path, not only one route's.

Starlette answers a method mismatch from the first route whose path matches,
so ``OPTIONS /api/gains`` said ``Allow: GET`` although ``PUT`` exists too (two
routes share the path).  The handler here takes the methods from the app's own
OpenAPI paths, so ``Allow`` and the schema agree.
"""

from __future__ import annotations

import re

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

__all__ = ["install_allow_header"]


def install_allow_header(app: FastAPI) -> None:
    table: list[tuple[re.Pattern, set[str]]] | None = None
    exact: dict[str, set[str]] = {}

    def methods_for(path: str) -> set[str]:
        nonlocal table
        if table is None:
            table = []
            for template, ops in app.openapi().get("paths", {}).items():
                rx = re.compile("^" + re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template)) + "$")
                ms = {m.upper() for m in ops if m in ("get", "put", "post", "delete", "patch", "head", "options")}
                table.append((rx, ms))
                if "{" not in template:
                    exact[template] = ms
        if path in exact:  # a literal path shadows the templates (/sessions/active, not /sessions/{id})
            return exact[path]
        out: set[str] = set()
        for rx, ms in table:
            if rx.match(path):
                out |= ms
        return out

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException):
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            allowed = methods_for(request.url.path)
            if allowed:
                headers["Allow"] = ", ".join(sorted(allowed))
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers)
