"""Studies at scale: sweeps and robust tuning of the gains on Dask, and their report.

``mipexo sweep SPEC.toml`` runs grid x random x seeds points into
``DIR/results.parquet``; ``mipexo tune SPEC.toml`` tunes gains with Optuna over
a set of conditions; ``mipexo study report DIR`` draws the pictures.  See
docs/STUDIES.md.
"""

from ._runner import StudyResult, evaluate, local_client, run_study
from ._spec import StudySpec, load_spec, parse_spec, point_id
from ._table import COMPARED_EXCLUDED, ResultsTable, schema_for

__all__ = [
    "StudySpec", "load_spec", "parse_spec", "point_id",
    "run_study", "StudyResult", "evaluate", "local_client",
    "ResultsTable", "schema_for", "COMPARED_EXCLUDED",
]
