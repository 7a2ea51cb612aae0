"""The head-fit studies: the paper's §VII-A experiment (:mod:`.paper`) and the labelled population
of heads, placements and sensors that issue 14 asks for (:mod:`.population`, :mod:`.subjects`,
:mod:`.trials`, :mod:`.calibrate`, :mod:`.report`, :mod:`.study`)."""

from knitcap.studies.head_fit.paper import (
    PAPER,
    SCAN_FRONT,
    SCAN_SCALE,
    SCAN_UP,
    HeadFitStudy,
    HeadFitTrial,
    HeadSubject,
    default_scan_path,
    fit_best_spheroid,
    mannequin_subject,
    run_head_fit_study,
    run_trial,
    scan_subject,
    summarise,
    surface_samples,
    upper_head_vertices,
)

__all__ = [
    "PAPER",
    "SCAN_FRONT",
    "SCAN_SCALE",
    "SCAN_UP",
    "HeadFitStudy",
    "HeadFitTrial",
    "HeadSubject",
    "default_scan_path",
    "fit_best_spheroid",
    "mannequin_subject",
    "run_head_fit_study",
    "run_trial",
    "scan_subject",
    "summarise",
    "surface_samples",
    "upper_head_vertices",
]
