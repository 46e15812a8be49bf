"""An example rigval protocol plug-in: each camera's mean RMS reprojection residual against a limit.

Everything rigval needs is the :class:`ReprojectionCheck` class (registered under the entry-point
group ``rigval.protocols`` in ``pyproject.toml``) and its protocol file beside it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from rigval.estimator.pose.frames import resect_frames
from rigval.metrology.decision import decide
from rigval.protocols.base import Protocol, ProtocolResult, Schema, session_provenance
from rigval.protocols.scenario import static_session


def figure_rms(result):
    """Bar chart of each camera's mean RMS with its expanded uncertainty and the limit."""
    from rigval.protocols.figures import OURS, plt
    t = result.tables["rms_by_camera"]
    fig, ax = plt.subplots(figsize=(6, 2.8))
    ax.bar(t["camera"], t["mean_rms_px"], yerr=t["U_px"], color=OURS, capsize=3)
    ax.axhline(result.spec["limits"]["max_mean_rms_px"], color="#b22222", ls="--", lw=0.9)
    ax.set_ylabel("mean RMS (px)")
    return fig


class ReprojectionCheck(Protocol):
    name = "reprojection_check"
    schema = Schema(parameters={"sigma_px": ("float_or_null", None)},
                    limits={"max_mean_rms_px": ("px", "largest mean RMS reprojection residual of one camera")},
                    positive_limits=("max_mean_rms_px",))
    protocol_file = Path(__file__).with_name("reprojection_check.yaml")
    tables = (("rms_by_camera", "Mean RMS reprojection residual per camera (U: k = 2, from the frames' spread)",
               None),)
    figures = (("Mean RMS reprojection residual per camera, against the limit", figure_rms),)

    def run(self, spec, session=None, progress=None, executor=None):
        session = session if session is not None else static_session(spec.scenario)
        poses = resect_frames(session.rig, session.control_field, session.detections,
                              sigma_px=spec.parameters["sigma_px"], progress=progress)
        rms = poses[[f"rms_{name}_px" for name in session.rig.names]]
        n = rms.notna().sum().to_numpy()
        table = pd.DataFrame({"camera": session.rig.names, "n": n, "mean_rms_px": rms.mean().to_numpy(),
                              "U_px": 2.0 * rms.std(ddof=1).to_numpy() / np.sqrt(n)})
        limit = spec.limits["max_mean_rms_px"]
        verdicts = [decide(r.mean_rms_px, r.U_px, upper=limit, rule=spec.decision_rule,
                           criterion=f"mean RMS reprojection residual, {r.camera}", unit="px",
                           uncertainty="k = 2, standard error of the mean over the frames")
                    for r in table.itertuples(index=False)]
        return ProtocolResult(self.name, spec.version, spec.title, spec.to_dict(), {"rms_by_camera": table}, verdicts,
                              {"worst_mean_rms_px": float(table["mean_rms_px"].max())},
                              {"session": session_provenance(session)})
