"""Ground-truth measuring in one place (never used by the agents, the search or the recycler
while they work):

* :mod:`~evaluation.ground_truth` — replaying a mined path on a fresh virtual phone and
  checking the task (``confirmed``);
* :mod:`~evaluation.mining` — mining success ratio, data quality and reproducibility (``m2 eval quality``);
* :mod:`~evaluation.steps` — step metrics of an agent's predictions: action-type accuracy,
  step success rate, episode success (``m2 eval steps`` / ``m2 eval run``);
* :mod:`~evaluation.recycling` — is a recycled intent correct;
* :mod:`~evaluation.diversity` — how spread out the intents are (t-SNE, dispersion);
* :mod:`~evaluation.greedy` — greedy episodes of the agents without the search.
"""
