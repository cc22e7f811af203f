"""The Trials page, served by the console itself: ``/trials`` (HTML) and its script and styles (no CDN).

The page is plain HTML and JavaScript (``static/``); its plots are SVG drawn by
the page's own ~80 lines of code (``static/plot.js``), so it needs nothing from
the network.  It talks only to the REST routes of :mod:`console.catalog._api`.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse

__all__ = ["page_router", "STATIC"]

STATIC = Path(__file__).with_name("static")
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8"}

page_router = APIRouter(include_in_schema=False)


@page_router.get("/trials")
def trials_page() -> FileResponse:
    return FileResponse(STATIC / "trials.html", media_type=_TYPES[".html"], headers={"Cache-Control": "no-cache"})


@page_router.get("/trials/static/{name}")
def trials_static(name: str) -> FileResponse:
    p = STATIC / name
    if "/" in name or name.startswith(".") or p.suffix not in _TYPES or not p.is_file():
        raise HTTPException(404, f"no {name!r}")
    return FileResponse(p, media_type=_TYPES[p.suffix], headers={"Cache-Control": "no-cache"})
