"""A prior on the head's proportions for the unseen back of the head (issue 14, item 3).

From one diagonal view the back of the head is never seen, and the paper ties b = c to the height
above the nose tip (b = c = 3/4 d_vert, never optimised). With :class:`ProportionPrior` the
refinement (:mod:`knitcap.head.refine`) optimises b = c as well, and adds to the mean squared
distance the penalty

    weight * ((a / b - ratio_mean) / ratio_sd)^2        (m^2)

where a / b is the proportion of the head's best oblate spheroid: half its breadth over its
length-and-height semi-axis. The visible sides fix a well, the visible front and top fix the
centre, and the prior says how long a head with that breadth is.

The default ratio (:data:`DEFAULT_PRIOR`) is that of the best spheroids of the tuning population's
heads (:mod:`knitcap.studies.head_fit.population`), whose breadth, length and height are drawn
from the adult ranges of the ANSUR II survey (Gordon et al. 2014) with the cephalic index in
0.68-0.90; the weight was chosen on the same tuning population (never on the reported one).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ProportionPrior:
    """A Gaussian prior on a / b of the head's spheroid, weighted in m^2 per squared z-score."""

    ratio_mean: float
    ratio_sd: float
    weight: float

    def __post_init__(self) -> None:
        if not (0.3 < self.ratio_mean < 1.5 and 0 < self.ratio_sd < 1 and 0 <= self.weight < 1):
            raise KnitcapError(f"implausible proportion prior {asdict(self)}")

    def penalty(self, a: ArrayLike, b: ArrayLike) -> FloatArray:
        """The penalty (m^2) of semi-axes a and b = c."""
        z = (np.asarray(a, float) / np.asarray(b, float) - self.ratio_mean) / self.ratio_sd
        return self.weight * z * z

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


DEFAULT_PRIOR = ProportionPrior(ratio_mean=0.80, ratio_sd=0.08, weight=1e-6)


BACK_MODES = ("outline", "silhouette", "no-return", "prior", "both", "paper")
"""How the unseen back of the head is sized: the head's outline in the image together with the
silhouette's free space (the default, :mod:`knitcap.head.outline`), the silhouette's free space
alone, with the no-return pixels, the proportion prior, the prior and the free space, or the
paper's b = c = 3/4 d_vert (not optimised)."""
DEFAULT_BACK = "outline"


def back_options(
    mode: str,
    outline_weight: float | None = None,
    *,
    triaxial: bool = True,
    rim_incidence: float | None = None,
) -> dict[str, Any]:
    """``fit_head`` keyword arguments for a :data:`BACK_MODES` mode; ``outline_weight`` (only with
    "outline") replaces :data:`knitcap.head.outline.OUTLINE_WEIGHT`; ``triaxial`` False (only with
    "outline": ``--no-triaxial``) refines the spheroid directly; ``rim_incidence`` (degrees, only
    with "outline") replaces the rim's incidence measured on the frame (:mod:`knitcap.head.rim`)."""
    from knitcap.checks import check_float

    if mode not in BACK_MODES:
        raise KnitcapError(f"--back must be one of {', '.join(BACK_MODES)}, got {mode!r}")
    if outline_weight is not None and mode != "outline":
        raise KnitcapError(f"--outline-weight is only used with --back outline, not --back {mode}")
    if not triaxial and mode != "outline":
        raise KnitcapError(f"--no-triaxial is only used with --back outline, not --back {mode}")
    if rim_incidence is not None and mode != "outline":
        raise KnitcapError(f"--rim-incidence is only used with --back outline, not --back {mode}")
    out: dict[str, Any] = {
        "silhouette": mode in ("outline", "silhouette", "no-return", "both"),
        "prior": DEFAULT_PRIOR if mode in ("prior", "both") else None,
        "outline": mode == "outline",
        # the footprint weights were chosen with the outline (knitcap.head.footprint); the other
        # modes keep the paper's plain mean, as they were measured
        "footprint": mode == "outline",
    }
    if mode == "no-return":  # the silhouette with the pixels without a reading (knitcap.head.no_return)
        out["no_return"] = True
    if outline_weight is not None:
        out["outline_weight"] = check_float("--outline-weight", outline_weight, 0.0, 100.0)
    if mode == "outline":  # the triaxial refinement and the rim were chosen with the outline
        out["triaxial"] = bool(triaxial)
        out["rim_incidence_deg"] = (
            None if rim_incidence is None else check_float("--rim-incidence", rim_incidence, 45.0, 90.0)
        )
    return out
