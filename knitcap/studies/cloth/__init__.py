"""The cloth world's studies (issue 15): each a ``knitcap study cloth-*`` subcommand.

* :mod:`.perception`: the measured error of the §III pipeline (the perceived-head model of the
  cloth world's variability);
* :mod:`.outcome_map`: the probability of success against constant phi, under the variability;
* :mod:`.learners`: the paper's learner, plain Active-CMA-ES and the failure-structure learner,
  many sessions each, with a paired comparison;
* :mod:`.uncover`: the search for the eye-uncovering pull and its evaluation after learned policies;
* :mod:`.transfer`: learned policies replayed on other heads.

Every study is a list of independent tasks run by :func:`knitcap.studies.runner.run_tasks` (local
processes or a Dask cluster), its rows appended to a :class:`~knitcap.studies.runner.ResultsCSV`
as each task finishes (resumable), every random choice drawn from a named seed stream, so that the
rows are the same for any number of workers.
"""
