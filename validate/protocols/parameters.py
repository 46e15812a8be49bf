"""Parameters that several protocols take, declared once: each protocol's :class:`~.spec.Schema` uses these."""

from __future__ import annotations

from ..estimator.pose.losses import LOSS_CHOICES, ROBUST
from ..io.schema import Field

SIGMA_PX = Field("float", None, "px", lo=0.0, lo_open=True, nullable=True,
                 doc="one image sigma for every spot; null: each spot's own (with the rig file's model_sigma_px), "
                     "or unit weights")
LOSS = Field("str", ROBUST, choices=tuple(LOSS_CHOICES),
             doc="robust: data snooping removes and counts outliers; or linear, huber, cauchy")
CONFIDENCE = Field("float", 0.95, lo=0.5, hi=0.9999, doc="confidence level of the intervals")

RESECTION = {"sigma_px": SIGMA_PX, "loss": LOSS}


def seed(default: int) -> Field:
    """A random seed (a whole number >= 0) with its default.

    Parameters
    ----------
    default : int

    Returns
    -------
    Field
    """
    return Field("int", default, lo=0, doc="seed of the synthetic session's random draws")
