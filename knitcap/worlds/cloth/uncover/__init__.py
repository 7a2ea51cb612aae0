"""The eye-uncovering motion of paper §VIII in the cloth world, and how much of the eyes the cap covers.

Paper §VIII: "the robot tends to pull the cap too far over the face of the styrofoam head. [...] we
have implemented a heuristic to uncover the eyes subsequently (Fig. 11(c)): The robot grasps the
knit cap at the highest intersection point between the fabric and the symmetry plane of the face,
and pulls it backward along a line whose angle and length have been derived empirically."

After a rollout, the final state of the :class:`~knitcap.worlds.cloth.sim.ClothSim` is copied
into a variant of its model (edited with :class:`mujoco.MjSpec`) with one more mocap body, the
*finger*, and one more ``connect`` equality (off at first). The motion (:mod:`.motion`):

1. **Grasp point** (:mod:`.grasp`): the cap's mid-surface is cut with the symmetry plane of the
   *perceived* head (the policy head, as a robot sees it); the highest point of the cut on the face
   side is the grasp point, the nearest vertex of its triangle the pinched vertex.
2. **Pinch**, ``hold_time``; **pull** ``length`` metres along the line at ``angle`` above the
   perceived head's horizontal towards its back, at ``speed``; a slip above ``slip_force``.
3. **Release and settle**, then the world's **nod** (the cap must sit firmly).

The eyes (:mod:`.eyes`) are measured on the true head before and after. The motion succeeds
(:attr:`UncoverResult.success`) when the cap is still on the head (the world's test, after the nod)
and at most ``threshold`` (0.1) of the eye region is covered. :func:`overpull_trajectory` makes the
robot's habit (the cap pulled too far over the face); the search for the pull and its evaluation are
``knitcap study cloth-uncover`` (:mod:`knitcap.studies.cloth.uncover`).

Modules: :mod:`.params`, :mod:`.grasp`, :mod:`.eyes`, :mod:`.overpull`, :mod:`.scene`,
:mod:`.motion`, :mod:`.result`, :mod:`.run`.
"""

from __future__ import annotations

from knitcap.worlds.cloth.uncover.eyes import covered_mask, eye_coverage, eye_points
from knitcap.worlds.cloth.uncover.grasp import Grasp, grasp_point
from knitcap.worlds.cloth.uncover.overpull import overpull_trajectory
from knitcap.worlds.cloth.uncover.params import UncoverParams
from knitcap.worlds.cloth.uncover.result import UncoverResult
from knitcap.worlds.cloth.uncover.run import uncover_eyes, uncover_from_state
from knitcap.worlds.cloth.uncover.scene import FINGER_EQ_NAME, FINGER_NAME, finger_spec

__all__ = [
    "FINGER_EQ_NAME",
    "FINGER_NAME",
    "Grasp",
    "UncoverParams",
    "UncoverResult",
    "covered_mask",
    "eye_coverage",
    "eye_points",
    "finger_spec",
    "grasp_point",
    "overpull_trajectory",
    "uncover_eyes",
    "uncover_from_state",
]
