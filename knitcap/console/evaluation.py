"""Evaluation mode: the optimized policy run a number of times and its labels tallied (paper §VII-C).

"We conducted ten trials in which the robot followed the optimized policy" (§VII-C): an
evaluation runs one policy (the optimizer's mean, the optimized policy; or the best labelled
rollout's policy) ``trials`` times; each trial is a :class:`~knitcap.console.jobs.Job`
(``trial:<evaluation>:<n>``) that is run, stopped and labelled like a rollout, but its label goes
to the tally, not to the learner. Evaluations of a session are numbered 1, 2, ...; opening one and
closing it are journal events (``evaluation``, ``closed``), so a restarted console reopens the
last one where it stood. Trial ``n`` of evaluation ``e`` of a session with seed ``s`` has the seed
stream ``[s, 7, e, n]`` (:data:`knitcap.seeds.EVALUATION`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from knitcap import seeds
from knitcap.checks import check_choice, check_int
from knitcap.console.errors import ConsoleConflict, NotFound
from knitcap.console.jobs import Job, trial_key
from knitcap.console.journal import Journal
from knitcap.outcome import LABELS

EVALUATION_TRIALS = 10
"""Trials of an evaluation by default: "we conducted ten trials" (§VII-C)."""
TRIALS_MAX = 100
"""The most trials one evaluation may have."""
POLICIES = ("mean", "best")
"""The policies an evaluation can run: the optimizer's mean, or the best labelled rollout's."""


def check_trials(value: Any) -> int:
    """The number of trials of an evaluation: an integer in [1, :data:`TRIALS_MAX`]."""
    return check_int("trials", value, 1, TRIALS_MAX)


def check_policy(value: Any) -> str:
    """The policy of an evaluation: one of :data:`POLICIES`."""
    return check_choice("policy", value, POLICIES)


@dataclass
class Evaluation:
    """Evaluation ``id`` of a session: ``trials`` runs of ``controls`` (the ``policy``)."""

    id: int
    trials: int
    policy: str
    controls: list[float]
    closed: bool = False

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def jobs(self, session_seed: int) -> list[Job]:
        """Its trials as jobs (queued; the caller replays them from the journal)."""
        return [
            Job(
                trial_key(self.id, i),
                "trial",
                np.asarray(self.controls, float),
                seeds.derive(int(session_seed), seeds.EVALUATION, self.id, i),
                evaluation=self.id,
                trial=i,
            )
            for i in range(1, self.trials + 1)
        ]


def controls_of(session: Any, policy: str) -> list[float]:
    """The control points of ``policy``: the optimizer's mean (the optimized policy) or the best
    labelled rollout's (a :class:`ConsoleConflict` before the first label)."""
    if policy == "mean":
        return [float(c) for c in session.mean]
    best = session.result().best_controls
    if best is None:
        raise ConsoleConflict("no rollout has been labelled yet: there is no best policy")
    return [float(c) for c in best]


def _evaluation_of(journal: Journal, session_id: int, event: Any) -> Evaluation:
    n = int(event.job.split(":")[1])
    d = event.data
    closed = bool(journal.events(session_id, job=f"evaluation:{n}", kind="closed"))
    return Evaluation(n, int(d["trials"]), str(d["policy"]), [float(c) for c in d["controls"]], closed)


def start(journal: Journal, session_id: int, trials: int, policy: str, controls: list[float]) -> Evaluation:
    """Open the session's next evaluation (journalled before it is returned)."""
    n = len(journal.events(session_id, kind="evaluation")) + 1
    journal.add(
        session_id,
        f"evaluation:{n}",
        "evaluation",
        {"trials": int(trials), "policy": policy, "controls": controls},
        key=f"evaluation:{session_id}:{n}",
    )
    return Evaluation(n, int(trials), policy, controls)


def last(journal: Journal, session_id: int) -> Evaluation | None:
    """The session's last evaluation (open or closed), None without one."""
    evs = journal.events(session_id, kind="evaluation")
    return _evaluation_of(journal, session_id, evs[-1]) if evs else None


def close(journal: Journal, session_id: int, evaluation: Evaluation) -> None:
    """Leave evaluation mode (journalled; the trials stay in the journal)."""
    n = evaluation.id
    journal.add(session_id, f"evaluation:{n}", "closed", {}, key=f"closed:{session_id}:{n}")
    evaluation.closed = True


def summary(evaluation: Evaluation, trials: list[Job]) -> dict[str, Any]:
    """The tally of an evaluation whose trials are on the board."""
    labels = [j.label for j in trials if j.label is not None]
    return {
        **evaluation.to_dict(),
        "tally": {lbl: labels.count(lbl) for lbl in LABELS},
        "labelled": len(labels),
        "jobs": [
            {
                "key": j.key,
                "path": j.path,
                "trial": j.trial,
                "phase": j.phase,
                "label": j.label,
                "theta_fail": j.theta_fail,
            }
            for j in trials
        ],
    }


def stored_summary(journal: Journal, session_id: int, n: int) -> dict[str, Any]:
    """The tally of evaluation ``n`` from the journal alone (an evaluation that is not open)."""
    rows = journal.events(session_id, job=f"evaluation:{n}", kind="evaluation")
    if not rows:
        raise NotFound(f"no evaluation {n} in session {session_id}")
    labels = [e.data["label"] for e in journal.events(session_id, job_prefix=f"trial:{n}:", kind="label")]
    ev = _evaluation_of(journal, session_id, rows[0])
    return {
        **ev.to_dict(),
        "closed": True,
        "tally": {lbl: labels.count(lbl) for lbl in LABELS},
        "labelled": len(labels),
        "jobs": [],
    }
