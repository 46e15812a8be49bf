"""LEDs of the control field that never light: predicted in a camera's image at the poses measured, never seen.

A dead or covered LED lowers a camera's count of spots silently; listed here it tells the lab which one to
replace or uncover. An LED is reported only when no camera labelled it anywhere in the capture (an LED that one
camera sees and another does not is outside the other's emission cone, not dead), for each camera that should
have seen it in at least ``min_frames`` of the poses: in front of it, inside its image by ``margin_px``, within
``max_range_mm``, and, where the control field states the LEDs' emission directions (``nx, ny, nz``), facing
the camera (less than 90 deg off its direction). Without them an LED facing away from every camera that has it in
view is reported too: the report asks, it does not judge.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..geometry.visibility import visible_points

COLUMNS = ["led_id", "camera", "frames_predicted", "frames_checked", "u_px", "v_px"]
MAX_POSES = 50          # poses checked, evenly over the capture


def leds_never_seen(rig, field, T_world_rig: np.ndarray, labelled_leds, *, margin_px: float = 20.0,
                    max_range_mm: float = 15000.0, min_frames: int = 3) -> pd.DataFrame:
    """The LEDs predicted in a camera's image but never labelled in the capture.

    Parameters
    ----------
    rig, field : the rig and control field (world frame, mm).
    T_world_rig : (S, 4, 4) the poses measured (every still frame, or each station's mean).
    labelled_leds : the LED ids labelled anywhere in the capture (any camera).
    margin_px, max_range_mm, min_frames : see the module text.

    Returns
    -------
    DataFrame, one row per LED and camera: :data:`COLUMNS` (``u_px, v_px`` the mean predicted position, px).
    """
    T = np.asarray(T_world_rig, float).reshape(-1, 4, 4)
    if len(T) > MAX_POSES:
        T = T[np.linspace(0, len(T) - 1, MAX_POSES).round().astype(int)]
    seen = set(pd.Series(list(labelled_leds), dtype=object).dropna().astype(str))
    never = np.array([str(i) not in seen for i in field.ids])
    if not never.any() or not len(T):
        return pd.DataFrame(columns=COLUMNS)
    frame, cam, led, uv = visible_points(rig, field.xyz, T, normals=field.normals, margin_px=margin_px,
                                         max_range_mm=max_range_mm)
    keep = never[led]
    df = pd.DataFrame({"led": led[keep], "camera": np.asarray(rig.names, object)[cam[keep]], "frame": frame[keep],
                       "u_px": uv[keep, 0], "v_px": uv[keep, 1]})
    g = df.groupby(["led", "camera"], sort=True)
    out = g.agg(frames_predicted=("frame", "nunique"), u_px=("u_px", "mean"), v_px=("v_px", "mean")).reset_index()
    out = out[out["frames_predicted"] >= min_frames]
    out.insert(0, "led_id", field.ids[out["led"].to_numpy()].astype(str))
    out["frames_checked"] = len(T)
    return out[COLUMNS].reset_index(drop=True)


def never_seen_notes(table: pd.DataFrame, listed: int = 10) -> list[str]:
    """One sentence per LED never seen (the first ``listed``), for the report.

    Parameters
    ----------
    table : pandas.DataFrame, the LEDs never seen where predicted visible: one row per LED and camera
        (``led_id``, ``camera``, ``frames_predicted``, ``frames_checked``, ``u_px``, ``v_px``).
    listed : int, how many LEDs are named; a last sentence counts the rest.

    Returns
    -------
    list of str
    """
    if not len(table):
        return []
    out = []
    for led, rows in list(table.groupby("led_id", sort=True))[:listed]:
        where = "; ".join(f"{r.camera} in {r.frames_predicted} of {r.frames_checked} poses, near ({r.u_px:.0f}, "
                          f"{r.v_px:.0f}) px" for r in rows.itertuples())
        out.append(f"LED {led} never seen where it should be visible ({where}): dead or covered?")
    more = table["led_id"].nunique() - listed
    if more > 0:
        out.append(f"{more} more LEDs never seen where they should be visible (table leds_never_seen).")
    return out
