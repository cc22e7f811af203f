"""Named gain presets (per subject or lab-wide) and the warm-start lookup of the catalogue."""

from __future__ import annotations

import json
import time

from backend.params import ParameterError

__all__ = ["PresetsMixin"]


class PresetsMixin:
    """Presets and warm-start queries; mixed into :class:`console.catalog.Catalog` (uses its ``_q`` and ``subject``)."""

    # -- presets -------------------------------------------------------------------
    def save_preset(self, name: str, gains: dict, *, subject: int | str | None = None, source: str = "") -> dict:
        """Save (or overwrite) a named gain preset, checked with :class:`backend.gains.Gains`'s ranges."""
        from backend.gains import Gains

        name = (name or "").strip()
        if not name or len(name) > 64:
            raise ParameterError("Preset.name", name, "a non-empty name of at most 64 characters")
        values = Gains.from_dict(dict(gains)).to_dict()  # ParameterError names the gain and its range
        key = self.subject(subject)["id"] if subject is not None else 0
        self._q(
            "INSERT INTO presets (name, subject_key, gains, source, created) VALUES (?, ?, ?, ?, ?) "
            "ON CONFLICT (name, subject_key) DO UPDATE SET gains = excluded.gains, source = excluded.source, created = excluded.created",
            (name, key, json.dumps(values), source, time.time()),
        )
        return self.preset(name, subject=subject)

    def presets(self, *, subject: int | str | None = None) -> list[dict]:
        """Lab-wide presets and (with ``subject``) that subject's."""
        key = self.subject(subject)["id"] if subject is not None else 0
        return [self._preset_out(p) for p in self._q("SELECT * FROM presets WHERE subject_key IN (0, ?) ORDER BY subject_key DESC, name", (key,))]

    def preset(self, name: str, *, subject: int | str | None = None) -> dict:
        """The subject's preset ``name``, else the lab-wide one; KeyError if neither exists."""
        key = self.subject(subject)["id"] if subject is not None else 0
        rows = self._q("SELECT * FROM presets WHERE name = ? AND subject_key IN (0, ?) ORDER BY subject_key DESC", (name, key))
        if not rows:
            raise KeyError(f"no preset {name!r}")
        return self._preset_out(rows[0])

    def delete_preset(self, name: str, *, subject: int | str | None = None) -> None:
        p = self.preset(name, subject=subject)
        self._q("DELETE FROM presets WHERE id = ?", (p["id"],))

    def _preset_out(self, p: dict) -> dict:
        key = p.pop("subject_key")
        p["subject_id"] = key or None
        p["subject"] = self.subject(key)["code"] if key else None
        return p

    # -- warm start ----------------------------------------------------------------
    def warm_start_for(self, *, subject: int | str | None, leg: str, pilot: str) -> dict | None:
        """The newest stored predictor state of a finished trial of this subject, leg and pilot kind, or None.

        Returns:
            ``{"trial_id", "file_id", "path", "sha256", "started"}`` of the candidate.
        """
        if subject is None:
            return None
        sid = self.subject(subject)["id"]
        rows = self._q(
            "SELECT t.id AS trial_id, f.id AS file_id, f.path, f.sha256, t.started FROM files f JOIN trials t ON f.trial_id = t.id "
            "JOIN sessions e ON t.session_id = e.id WHERE f.kind = 'warm_start' AND e.subject_id = ? AND t.leg = ? AND t.pilot = ? "
            "AND t.status = 'done' ORDER BY t.started DESC LIMIT 1",
            (sid, leg, pilot),
        )
        return rows[0] if rows else None
