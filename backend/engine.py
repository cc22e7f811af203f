"""The engine: one tick = read -> predict -> control -> safety -> write -> publish.

The same :class:`Engine` runs offline in lockstep (``run_lockstep``: no
sleeping, deterministic, as fast as the CPU allows) and live under a real-time
clock that calls :meth:`Engine.tick` on absolute deadlines.  Nothing here
blocks, logs or touches the disk; the sink it publishes to must not either.
"""

from __future__ import annotations

from typing import Callable, Protocol

from .gains import GainStore, Gains
from .plant import Plant, PlantFault
from .safety import Safety
from .types import ZERO_COMMAND, Command, PlantState, Prediction

__all__ = ["Engine", "Controller", "Predictor", "Sink"]


class Predictor(Protocol):
    """Interaction predictor (eqs. 1-5, Alg. 1)."""

    def reset(self) -> None: ...

    def step(self, state: PlantState, dt: float, gains: Gains) -> Prediction: ...


class Controller(Protocol):
    """Turns a state and a prediction into a torque command (eqs. 6-7)."""

    name: str

    def reset(self) -> None: ...

    def step(self, state: PlantState, pred: Prediction, gains: Gains) -> Command: ...


Sink = Callable[[PlantState, Prediction, Command, int], None]
"""Called once per tick with (state, prediction, command written, fault code); must not block."""

_IDLE_PREDICTION = Prediction(phi=0.0, omega=0.0, theta_hat=float("nan"), dtheta_hat=float("nan"), authority=0.0)


class Engine:
    """Runs one plant with one controller.  Threading: every method but ``request_*`` belongs to one thread.

    Args:
        plant: the leg (simulated or a rig).
        controller: SAC or MIP.
        predictor: interaction predictor; runs in every mode so that switching
            SAC -> MIP finds it warm.
        gains: a GainStore (live) or a fixed Gains value.
        safety: limits and latches (default limits if omitted).
        sink: per-tick telemetry consumer (offline log, shared-memory ring).
        slew_time: seconds over which a gain change is blended in (0: at once).
    """

    def __init__(
        self,
        plant: Plant,
        controller: Controller,
        predictor: Predictor,
        *,
        gains: GainStore | Gains | None = None,
        safety: Safety | None = None,
        sink: Sink | None = None,
        slew_time: float = 0.1,
    ) -> None:
        self.plant = plant
        self.controller = controller
        self.predictor = predictor
        self.store = gains if isinstance(gains, GainStore) else GainStore(gains)
        self.safety = safety if safety is not None else Safety()
        self.sink = sink
        self.dt = float(plant.dt)
        self.slew_time = float(slew_time)
        self.t = 0.0
        self.ticks = 0
        self.exceptions = 0
        self.last_error = ""
        self._gains = self.store.current
        self._target = self._gains
        self._slew_from = self._gains
        self._slew_s = 1.0

    # -- lifecycle -------------------------------------------------------
    def start(self) -> None:
        """Start the plant and reset controller and predictor (may raise PlantFault)."""
        self.t = 0.0
        self.ticks = 0
        self._gains = self._target = self._slew_from = self.store.current
        self._slew_s = 1.0
        self.controller.reset()
        self.predictor.reset()
        self.plant.start()

    def stop(self) -> None:
        """Zero torque, drive off, release the plant; idempotent and never raises."""
        self._write_safe()
        try:
            self.plant.stop()
        except Exception as exc:  # the plant's own stop already commands zero torque
            self._note(exc)

    # -- one tick --------------------------------------------------------
    def _slewed_gains(self) -> Gains:
        target = self.store.current
        if target is not self._target:  # a new value: blend from where we are
            self._slew_from = self._gains
            self._target = target
            self._slew_s = 0.0
        if self._slew_s < 1.0:
            self._slew_s = 1.0 if self.slew_time <= 0 else min(1.0, self._slew_s + self.dt / self.slew_time)
            self._gains = self._slew_from.blend(target, self._slew_s) if self._slew_s < 1.0 else target
        return self._gains

    def tick(self) -> Command:
        """One control period at engine time ``self.t``; returns the command written.

        Never raises: a PlantFault or any exception from the controller latches a
        fault and writes zero torque.
        """
        t = self.t
        safety = self.safety
        try:
            state = self.plant.read(t, self.dt)
        except PlantFault as exc:
            safety.trip(exc.name, exc.reason)
            self._write_safe()
            self._advance()
            return ZERO_COMMAND
        except Exception as exc:  # a driver bug must not kill the loop
            self._note(exc)
            safety.trip("plant_fault", f"{type(exc).__name__}: {exc}")
            self._write_safe()
            self._advance()
            return ZERO_COMMAND
        try:
            # the settled case inline (no new value, no blend under way): one identity test a tick
            gains = self._gains if (self.store.current is self._target and self._slew_s >= 1.0) else self._slewed_gains()
            pred = self.predictor.step(state, self.dt, gains)
            cmd = self.controller.step(state, pred, gains)
        except Exception as exc:
            self._note(exc)
            safety.trip("controller_error", f"{type(exc).__name__}: {exc}")
            pred, cmd = _IDLE_PREDICTION, ZERO_COMMAND
        cmd = safety.check(state, cmd)
        try:
            self.plant.write(cmd)
        except PlantFault as exc:
            safety.trip(exc.name, exc.reason)
        except Exception as exc:
            self._note(exc)
            safety.trip("plant_fault", f"{type(exc).__name__}: {exc}")
        sink = self.sink
        if sink is not None:
            sink(state, pred, cmd, 0 if safety.fault is None else safety.fault_code)
        self.ticks = ticks = self.ticks + 1
        self.t = ticks * self.dt  # as _advance: no accumulated rounding
        return cmd

    def run_lockstep(self, n_ticks: int, progress: Callable[[int], None] | None = None) -> None:
        """Run ``n_ticks`` ticks back to back (offline clock)."""
        tick = self.tick
        if progress is None:
            for _ in range(n_ticks):
                tick()
            return
        every = max(1, n_ticks // 100)
        for i in range(n_ticks):
            tick()
            if i % every == 0:
                progress(i)

    # -- helpers -----------------------------------------------------------
    def _advance(self) -> None:
        self.ticks += 1
        self.t = self.ticks * self.dt  # no accumulated rounding

    def _write_safe(self) -> None:
        try:
            self.plant.write(ZERO_COMMAND)
        except Exception as exc:  # nothing more we can do from here; the latch holds
            self._note(exc)

    def _note(self, exc: BaseException) -> None:
        self.exceptions += 1
        self.last_error = f"{type(exc).__name__}: {exc}"
