"""trainer: datasets from the log, training, and the progressive model-in-the-loop
(paper, section 3.4).  Not built yet (issue 8)."""
