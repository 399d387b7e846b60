"""recycler: intent recycling over finished trees (paper, section 3.3 and appendix A.5).

Reads the log, and appends recycling events to each finished tree's stream (see
docs/RECYCLING.md).  Importing the package registers the events and their meaning for the
reducer; :mod:`recycler.recycle` runs it, :mod:`recycler.agents` holds the filter and the
describer, :mod:`evaluation.diversity` the intent-diversity figures and
:mod:`evaluation.recycling` the ground-truth check used for measuring.
"""

from recycler import events  # noqa: F401  (registers the recycling events)
