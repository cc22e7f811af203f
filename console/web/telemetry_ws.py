"""The WebSocket telemetry: decimated samples and events as JSON."""

from __future__ import annotations

import asyncio
import json
import math
import time

from fastapi import (
    APIRouter,
    WebSocket,
    WebSocketDisconnect,
)

from backend.telemetry import GAIT_COLUMNS, joint_columns
from console.live.runtime import Event, Runtime
from console.web.routers import _clean, get_runtime
from sim.legs import LEG_NAMES, LEGS

__all__ = ["telemetry_router", "sample_json", "SAMPLE_KEYS", "JOINT_KEYS", "LEG_KEYS", "joint_keys"]

telemetry_router = APIRouter(tags=["telemetry"])


SAMPLE_KEYS = ("tick", "mono", "t", "theta_h", "theta", "theta_hat", "tau_h", "tau_hat_h", "tau_c", "tau_cmd", "phi", "authority", "fault", "mode", "trial", "gain_seq")


def joint_keys(joints: tuple[str, ...]) -> tuple[str, ...]:
    """Extra keys of a sample of a leg with these joints: ``n_joints``, ``leg``, ``<field>_<joint>`` ..., the gait columns."""
    return ("n_joints", "leg", *joint_columns(joints), *GAIT_COLUMNS)


JOINT_KEYS = ("n_joints", *joint_columns(("hip", "knee")), *GAIT_COLUMNS)
"""Extra keys of a two-link sample (``n_joints`` = 2): ``theta_h_hip`` ... ``authority_knee``, ``gait_phase``, ``stance``, ``speed``.
In a multi-joint sample the 1-DOF keys carry the first joint."""

LEG_KEYS: dict[str, tuple[str, ...]] = {spec.name: SAMPLE_KEYS + (joint_keys(spec.joints) if spec.n_joints > 1 else ()) for spec in LEGS.values()}
"""Every key of a sample, per leg: the message schema, generated from the joint names of the leg registry."""

_BY_CODE = [LEG_KEYS[name] for name in LEG_NAMES]


def sample_json(rec) -> dict:
    """One ring record as the WebSocket's ``sample`` message (the keys of its leg, :data:`LEG_KEYS`; NaN -> null)."""
    out = {}
    keys = _BY_CODE[int(rec["leg"])] if int(rec["n_joints"]) > 1 else SAMPLE_KEYS
    for k in keys:
        v = rec[k].item()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


@telemetry_router.websocket("/telemetry")
async def telemetry(ws: WebSocket, rate: float = 50.0):
    """Decimated samples as JSON (``{"type": "sample", ...}``) at ``rate`` Hz (1-200), and events (``{"type": "event", ...}``).

    ``mono`` is the engine's CLOCK_MONOTONIC at the tick, ``sent`` the console's
    at sending: on the same host ``time.monotonic() - mono`` on arrival is the
    engine -> WebSocket latency.
    """
    rt: Runtime = get_runtime(ws)
    await ws.accept()
    rate = min(200.0, max(1.0, float(rate)))
    period = 1.0 / rate
    loop = asyncio.get_running_loop()
    queue: asyncio.Queue = asyncio.Queue(maxsize=200)

    def on_event(ev: Event) -> None:
        def put() -> None:
            if not queue.full():
                queue.put_nowait(ev)

        loop.call_soon_threadsafe(put)

    rt.subscribe(on_event)
    last_n = 0
    try:
        await ws.send_text(json.dumps({"type": "hello", "rate": rate, "fields": list(SAMPLE_KEYS), "joint_fields": list(JOINT_KEYS), "legs": {k: list(v) for k, v in LEG_KEYS.items()}}))
        next_t = loop.time()
        while True:
            while not queue.empty():
                ev = queue.get_nowait()
                await ws.send_text(json.dumps(_clean({"type": "event", **ev.to_dict()})))
            n = rt.history.n
            if n != last_n:
                last = rt.history.last(1)
                last_n = n
                if len(last):
                    rec = last[0]
                    msg = sample_json(rec)
                    msg["type"] = "sample"
                    msg["sent"] = time.monotonic()
                    await ws.send_text(json.dumps(msg))
            next_t += period
            delay = next_t - loop.time()
            if delay < -period:  # fell behind: do not burst
                next_t = loop.time()
                delay = 0.0
            await asyncio.sleep(max(0.0, delay))
    except (WebSocketDisconnect, RuntimeError, ConnectionError):
        pass
    finally:
        rt.unsubscribe(on_event)


