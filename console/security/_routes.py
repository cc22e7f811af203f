"""``/api/control``: who holds control, take it (also over), give it back."""

from __future__ import annotations

from fastapi import APIRouter, Request
from pydantic import BaseModel

from ._context import current_principal

__all__ = ["control_router"]

control_router = APIRouter(tags=["control"])


class ControlState(BaseModel):
    holder: dict | None
    """``{"role", "address", "client"}`` of the client holding control, or null."""
    since: float | None
    """Wall-clock time (s since the epoch) it took control."""


def _sec(request: Request):
    return request.app.state.security


@control_router.get("/control", summary="Who holds control (one operator client at a time)", response_model=ControlState)
def get_control(request: Request) -> dict:
    return _sec(request).lease.status()


@control_router.post(
    "/control/take",
    summary="Take control, also over from another operator (logged, shown to every client)",
    response_model=ControlState,
)
def take_control(request: Request) -> dict:
    return _sec(request).lease.take(current_principal())


@control_router.post("/control/release", summary="Give control back", response_model=ControlState)
def release_control(request: Request) -> dict:
    sec = _sec(request)
    sec.lease.release(current_principal())
    return sec.lease.status()
