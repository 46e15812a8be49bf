"""The calibration report of a recalibration (HTML): what was adjusted, against which gauge, the parameter
changes with U, the residuals per camera and the strong correlations."""

from __future__ import annotations

from ..metrology.recalibration import CORRELATION_SHOWN, Recalibration
from .content import fmt
from .render import render_template
from .tables import presented


def calibration_html(recal: Recalibration, *, sessions, issued: str, field_observed: bool, outlier_alpha: float) -> str:
    """The recalibration report's HTML page.

    Parameters
    ----------
    recal : Recalibration, the adjustment and its tables.
    sessions : iterable of str, the captures' names.
    issued : str, the report's UTC date and time (ISO).
    field_observed : bool, whether the control field's coordinates were observations.
    outlier_alpha : float, the false-alarm probability of each spot centre's test.

    Returns
    -------
    str, the HTML (self-contained).
    """
    adj, rig = recal.adjustment, recal.stated
    held = [n for n in rig.names if n not in recal.free]
    adjusted = [f"{c}: extrinsics" for c in recal.free] + \
        [f"{c}: {', '.join(g)}" for c, g in recal.intrinsics.items()]
    return render_template("calibration.html.j2", {
        "calibration_id": recal.rig.calibration_id, "parent_id": rig.calibration_id or "(none)",
        "rig_serial": rig.serial or "(no serial)", "issued": issued, "method": recal.rig.metadata.get("method", ""),
        "sessions": list(sessions), "n_stations": len(recal.stations), "n_spots": int(len(adj.residuals_px)),
        "adjusted": "; ".join(adjusted), "held": held,
        "field_model": "coordinates observed with the survey's stated sigmas (adjusted with the rig)" if field_observed
        else "coordinates taken as known (the survey's sigmas not propagated)",
        "variance_factor": fmt(adj.variance_factor), "dof": adj.dof, "sigma_known": adj.sigma_known,
        "removed": int(adj.outliers.sum()) if adj.outliers is not None else 0, "outlier_alpha": outlier_alpha,
        "parameters": presented(recal.parameters, "Parameters adjusted: stated, adjusted, change, u and U"),
        "residuals": presented(recal.residuals, "Residuals per camera over the station-mean spot centres"),
        "correlations": presented(recal.correlations, f"Pairs correlated beyond {CORRELATION_SHOWN}")
        if len(recal.correlations) else [],
        "threshold": CORRELATION_SHOWN})
