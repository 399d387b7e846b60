"""recycler: intent recycling over finished trees (paper, section 3.3) — reads the log and
appends recycling events to each tree's stream.  Not built yet (issue 6)."""
