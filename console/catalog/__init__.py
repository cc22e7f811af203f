"""The trial catalogue: subjects, sessions, trials, gain changes, metrics, files and presets in one SQLite file.

Public face (docs/CATALOG.md):

* :class:`Catalog` -- the file and its repository API; :class:`CatalogError` when it cannot be used.
* :func:`attach` -- a live console's :class:`CatalogLink` (runtime events -> rows, in a writer thread;
  interrupted trials found at start).
* :data:`router` -- the REST routes (``/api/subjects``, ``/api/sessions``, ``/api/trials``, ``/api/presets``)
  and :data:`page_router` -- the Trials page (``/trials``).
* :func:`read_trial`, :func:`trial_metrics` -- a trial's .rrd read back, and its figures.
"""

from ._live import CatalogLink, attach, recover_interrupted
from ._rrd import TrialData, read_trial, trial_metrics
from ._schema import SCHEMA_VERSION
from ._store import SUBJECT_FIELDS, Catalog, CatalogError

__all__ = [
    "Catalog",
    "CatalogError",
    "CatalogLink",
    "SCHEMA_VERSION",
    "SUBJECT_FIELDS",
    "TrialData",
    "attach",
    "read_trial",
    "recover_interrupted",
    "trial_metrics",
    "routers",
]


def routers():
    """The catalogue's FastAPI routers (REST and the Trials page), for ``app.include_router``."""
    from ._api import router
    from ._page import page_router

    return (router, page_router)
