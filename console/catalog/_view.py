"""The catalogue's controls in the viser view: session line, gain presets (save / load), warm or cold predictor.

Callbacks run in viser's threads and talk to the catalogue (a few small SQLite
statements) and to the runtime's gain store; never to the engine.
"""

from __future__ import annotations

from typing import Callable

from backend.params import ParameterError

from ._store import CatalogError
from ._warm import warm_start_offer

__all__ = ["CatalogGui", "add_catalog_gui"]

NONE = "(no presets)"


class CatalogGui:
    """Handle of the *Presets* folder (see :func:`add_catalog_gui`)."""

    def __init__(self, server, runtime, link, say: Callable[[str], None]) -> None:
        self.rt, self.link, self.say = runtime, link, say
        gui = server.gui
        with gui.add_folder("Presets"):
            self.info = gui.add_markdown("")
            self.choice = gui.add_dropdown("Preset", (NONE,), initial_value=NONE, hint="named gain presets: the session subject's and lab-wide ones")
            self.load_btn = gui.add_button("Load preset", hint="set the gains to the preset (the engine slews to them)")
            self.name = gui.add_text("Preset name", initial_value="")
            self.save_btn = gui.add_button("Save gains as preset", hint="save the current gains under this name (for the session's subject)")
        self.load_btn.on_click(lambda e: self._guard(self.load))
        self.save_btn.on_click(lambda e: self._guard(self.save))
        self.refresh()

    def _subject(self):
        link = self.link
        if link.catalog is None or link.active_session is None:
            return None
        return link.catalog.session(link.active_session).get("subject_id")

    def _guard(self, fn) -> None:
        try:
            fn()
        except (ParameterError, KeyError, CatalogError) as exc:
            self.say(f"**refused:** {exc.args[0] if isinstance(exc, KeyError) else exc}")

    def refresh(self) -> None:
        """Preset names and the info line (call after a change elsewhere)."""
        try:
            cat = self.link.catalog
            names = tuple(p["name"] for p in cat.presets(subject=self._subject())) if cat is not None else ()
        except CatalogError:
            names = ()
        if (names or (NONE,)) != tuple(self.choice.options):
            self.choice.options = names or (NONE,)
        self.info.content = self.status_line()

    def load(self) -> None:
        name = self.choice.value
        if name == NONE:
            raise KeyError("no preset to load: save one first")
        p = self.link.catalog.preset(name, subject=self._subject())
        self.rt.gains.update(f"preset:{name}", **p["gains"])
        self.say(f"preset **{name}** loaded")

    def save(self) -> None:
        if self.link.catalog is None:
            raise CatalogError(self.link.error or "?", "unavailable")
        p = self.link.catalog.save_preset(self.name.value, self.rt.gains.current.to_dict(), subject=self._subject(), source="viser")
        self.refresh()
        self.choice.value = p["name"]
        self.say(f"preset **{p['name']}** saved")

    def status_line(self) -> str:
        """Session, subject and whether the predictor starts (or started) warm or cold."""
        try:
            return self._status_line()
        except (CatalogError, KeyError) as exc:
            return f"**catalogue** error: {exc}"

    def _status_line(self) -> str:
        link = self.link
        if link.catalog is None:
            return f"**catalogue** unavailable: {link.error}"
        cur = link.current
        if cur is not None:
            warm = cur.get("predictor_start") == "warm"
            pred = f"🔥 warm (from {cur['warm_start_from']})" if warm else "❄ cold"
            return f"**session** {link.active_session or '—'} · **predictor** {pred}" + (f" · preset {cur['gain_preset']}" if cur.get("gain_preset") else "")
        offer = warm_start_offer(link, leg=self.rt.leg, pilot=self.rt.pilot if self.rt.leg == "1dof" else "gait")
        nxt = f"warm start offered (trial {offer['trial_id']})" if offer else "cold (no stored predictor state)"
        return f"**session** {link.active_session or '—'} · **next predictor** {nxt}"


def add_catalog_gui(server, runtime, link, *, say: Callable[[str], None]) -> CatalogGui:
    """The *Presets* folder: session line, preset dropdown, load, name, save; predictor warm/cold."""
    return CatalogGui(server, runtime, link, say)
