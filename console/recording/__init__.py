"""Recordings: the Rerun trial recorder, its blueprint, replay helpers and the offline writer."""
