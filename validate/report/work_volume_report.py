"""The work-volume map's files: its grid as CSV and its figures with the sources in HTML and PDF.

The library (:mod:`rigval.metrology.work_volume`) makes the map; this module draws and writes it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import __version__
from ..io.errors import atomic_folder
from ..metrology.work_volume import WorkVolumeMap
from .figures import plt, svg_text
from .render import render_pdf, render_template
from .tables import presented

FILES = ("map_poses.csv", "map_positions.csv", "sources.csv", "map.html", "map.pdf")


def map_summary(result: WorkVolumeMap) -> dict:
    """Headline figures of a map: poses, the share determined and identifiable, the best and worst stds.

    Parameters
    ----------
    result : WorkVolumeMap

    Returns
    -------
    dict, ``positions``, ``orientations``, ``poses``, ``determined``, ``identifiable``, ``std_position_mm``
    and ``std_rotation_deg`` ([least, largest], None when no pose is determined), ``leds_min``, ``leds_max``.
    """
    p = result.poses
    det = np.isfinite(p["std_position_mm"])
    return {"positions": len(result.positions), "orientations": result.orientations, "poses": len(p),
            "determined": int(det.sum()), "identifiable": int(p["identifiable"].sum()),
            "std_position_mm": [float(p.loc[det, "std_position_mm"].min()), float(p.loc[det, "std_position_mm"].max())]
            if det.any() else None,
            "std_rotation_deg": [float(p.loc[det, "std_rotation_deg"].min()), float(p.loc[det, "std_rotation_deg"].max())]
            if det.any() else None,
            "leds_min": int(p["leds"].min()), "leds_max": int(p["leds"].max())}


def figure_map(result: WorkVolumeMap, field_xyz: np.ndarray | None = None, rig=None):
    """Heat maps of the volume, one column per height: the worst position std, the worst rotation std and
    the identifiable share of orientations over x and y; the LEDs (grey) and, in the first column, the rig's
    cameras at the volume's centre (their viewing directions at yaw 0) drawn over them.

    Parameters
    ----------
    result : WorkVolumeMap
    field_xyz : (N, 3) array, optional, mm, the LEDs, world frame.
    rig : Rig, optional.

    Returns
    -------
    matplotlib.figure.Figure
    """
    pos = result.positions
    heights = sorted(pos["iz"].unique())
    rows = (("worst_std_position_mm", "worst std, position (mm)", "viridis"),
            ("worst_std_rotation_deg", "worst std, rotation (deg)", "viridis"),
            ("identifiable_share", "orientations identifiable without a prior (share)", "RdYlGn"))
    pos = pos.assign(identifiable_share=pos["identifiable_orientations"] / pos["orientations"])
    nx, ny = result.volume.shape[0], result.volume.shape[1]
    ax_x, ax_y, _ = result.volume.axes()
    dx = (ax_x[1] - ax_x[0]) / 2 if nx > 1 else 250.0
    dy = (ax_y[1] - ax_y[0]) / 2 if ny > 1 else 250.0
    extent = (ax_x[0] - dx, ax_x[-1] + dx, ax_y[0] - dy, ax_y[-1] + dy)
    fig, axes = plt.subplots(3, len(heights), figsize=(2.6 * len(heights) + 1.2, 7.6), squeeze=False,
                             sharex=True, sharey=True)
    for r, (col, label, cmap) in enumerate(rows):
        values = pos[col].replace(np.inf, np.nan)
        finite = values[np.isfinite(values)]
        vmin, vmax = (0.0, 1.0) if col == "identifiable_share" else (
            (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0))
        for j, iz in enumerate(heights):
            ax = axes[r, j]
            grid = np.full((ny, nx), np.nan)
            sub = pos[pos["iz"] == iz]
            grid[sub["iy"].to_numpy(), sub["ix"].to_numpy()] = values[sub.index].to_numpy()
            im = ax.imshow(grid, origin="lower", extent=extent, cmap=cmap, vmin=vmin, vmax=vmax, aspect="equal")
            if field_xyz is not None:
                ax.scatter(field_xyz[:, 0], field_xyz[:, 1], s=1, c="0.55", lw=0)
            if rig is not None and j == 0 and r == 0:
                centre = np.array([(extent[0] + extent[1]) / 2, (extent[2] + extent[3]) / 2])
                for k in range(rig.n_cameras):
                    axis = rig.T_rig_cam[k, :3, 2][:2]
                    length = np.hypot(*axis)
                    if length > 0:
                        a = axis / length * 0.25 * (extent[1] - extent[0])
                        ax.annotate("", centre + a, centre, arrowprops={"arrowstyle": "->", "color": "k", "lw": 0.8})
            if r == 0:
                ax.set_title(f"z = {sub['z_mm'].iloc[0]:.0f} mm" if len(sub) else "", fontsize=8)
            if r == 2:
                ax.set_xlabel("x (mm)", fontsize=7)
            if j == 0:
                ax.set_ylabel("y (mm)", fontsize=7)
            ax.tick_params(labelsize=6)
        fig.colorbar(im, ax=list(axes[r]), shrink=0.9, pad=0.01).set_label(label, fontsize=7)
    fig.suptitle(f"Predicted over the work volume: {nx} x {ny} x {len(heights)} positions, "
                 f"{result.orientations} orientations each (the worst shown; white: not determined)", fontsize=9)
    return fig


def map_html(result: WorkVolumeMap, *, rig, field, inputs: dict, issued: str, laboratory: dict) -> str:
    """The map's HTML page (self-contained: the figure is embedded).

    Parameters
    ----------
    result : WorkVolumeMap
    rig : Rig
    field : ControlField
    inputs : dict, the files and options the map was made from.
    issued : str, UTC date and time (ISO).
    laboratory : dict, the laboratory's name and address.

    Returns
    -------
    str
    """
    v = result.volume
    s = map_summary(result)
    worst = result.positions.sort_values("worst_std_position_mm", ascending=False).head(10)
    ctx = {"title": "Work-volume map: what the layout can measure", "issued": issued, "lab": laboratory,
           "version": __version__, "summary": s, "inputs": inputs,
           "volume": {"low": ", ".join(f"{x:.0f}" for x in v.low), "high": ", ".join(f"{x:.0f}" for x in v.high),
                      "shape": " x ".join(str(int(n)) for n in v.shape)},
           "figure": svg_text(figure_map(result, field.xyz, rig)),
           "statements": presented(result.statements, "The error sources, each with where its size came from"),
           "worst": presented(worst, "The ten positions with the largest worst-orientation position std")}
    return render_template("map.html.j2", ctx)


def write_map(folder, result: WorkVolumeMap, *, rig, field, inputs: dict, issued: str, laboratory: dict,
              overwrite: bool = False) -> Path:
    """Write :data:`FILES` into ``folder`` as a whole (nothing is left half-written; an existing folder is
    replaced only with ``overwrite``).

    Parameters
    ----------
    folder : path.
    result, rig, field, inputs, issued, laboratory : as :func:`map_html` takes them.
    overwrite : bool

    Returns
    -------
    Path, the folder.
    """
    html = map_html(result, rig=rig, field=field, inputs=inputs, issued=issued, laboratory=laboratory)
    pdf = render_pdf(html)
    with atomic_folder(folder, overwrite=overwrite) as tmp:
        tmp = Path(tmp)
        result.poses.to_csv(tmp / "map_poses.csv", index=False)
        result.positions.to_csv(tmp / "map_positions.csv", index=False)
        result.statements.to_csv(tmp / "sources.csv", index=False)
        (tmp / "map.html").write_text(html, encoding="utf-8")
        (tmp / "map.pdf").write_bytes(pdf)
    return Path(folder)
