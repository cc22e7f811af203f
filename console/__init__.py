"""The operator's side and the composition root: CLI, API, viser view, Rerun recorder."""
