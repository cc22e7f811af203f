"""Studies at scale: sweeps and robust tuning of the gains on Dask, and their report.

The commands live in ``console/commands/{sweep,tune,study}.py``; ``_trial`` is the one
module that knows the offline simulator's API.  ``mipexo sweep SPEC.toml`` runs grid x random x seeds points into
``DIR/results.parquet``; ``mipexo tune SPEC.toml`` tunes gains with Optuna over
a set of conditions; ``mipexo study report DIR`` draws the pictures.  See
docs/STUDIES.md.
"""

from ._report import Report, report
from ._runner import Progress, StudyResult, evaluate, local_client, run_study
from ._spec import StudySpec, load_spec, parse_spec, point_id
from ._table import COMPARED_EXCLUDED, ResultsTable, schema_for
from ._tune import TuneResult, TuneSpec, load_gains_file, parse_tune, tune

__all__ = [
    "StudySpec", "load_spec", "parse_spec", "point_id",
    "run_study", "StudyResult", "Progress", "evaluate", "local_client",
    "ResultsTable", "schema_for", "COMPARED_EXCLUDED",
    "tune", "parse_tune", "TuneSpec", "TuneResult", "load_gains_file",
    "report", "Report",
]
