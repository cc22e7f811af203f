"""``mipexo robustness`` lives in :mod:`console.commands.robustness` (this name is kept for the issue's path)."""

from console.commands.robustness import add_arguments, plot, report, run, run_suite  # noqa: F401
