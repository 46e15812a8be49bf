"""Synthetic sessions from a protocol file's ``scenario`` mapping.

``scene``, ``capture`` and ``render`` hold :class:`~rigval.simulate.scene.SceneConfig`,
:class:`~rigval.simulate.capture.CaptureConfig` and
:class:`~rigval.simulate.render.RenderConfig` parameters; ``motion`` a motion kind and
its parameters. Unknown parameters are refused by name.
"""

from __future__ import annotations

import numpy as np

from ..simulate.capture import CaptureConfig, simulate_motion, simulate_static
from ..simulate.motion import make_motion
from ..simulate.render import RenderConfig
from ..simulate.scene import SceneConfig, default_pose, make_scene


def configs(scenario: dict):
    """The simulator's settings of a protocol file's ``scenario`` (each section's defaults where absent).

    Parameters
    ----------
    scenario : dict, with optional ``scene``, ``capture`` and ``render`` sections.

    Returns
    -------
    scene : Scene
    capture : CaptureConfig
    render : RenderConfig
    """
    scene = make_scene(SceneConfig.from_dict(scenario.get("scene") or {}))
    capture = CaptureConfig.from_dict(scenario.get("capture") or {})
    render = RenderConfig.from_dict(scenario.get("render") or {})
    return scene, capture, render


def static_session(scenario: dict, poses: np.ndarray | None = None, **capture_overrides):
    """A static capture of the scenario (at its default pose unless ``poses`` are given).

    Parameters
    ----------
    scenario : dict, as :func:`configs` takes it.
    poses : (n, 4, 4) array, optional, ``T_world_rig`` (mm) of each station.
    **capture_overrides : fields of :class:`CaptureConfig` to change.

    Returns
    -------
    Session
    """
    scene, capture, render = configs(scenario)
    for k, v in capture_overrides.items():
        setattr(capture, k, v)
    return simulate_static(scene, poses, capture, render)


def motion_session(scenario: dict, duration_s: float, **capture_overrides):
    """A dynamic capture along the scenario's ``motion: {kind: ..., <parameters>}``.

    Parameters
    ----------
    scenario : dict, as :func:`configs` takes it, with its ``motion`` (default a free-hand motion).
    duration_s : float, s.
    **capture_overrides : fields of :class:`CaptureConfig` to change.

    Returns
    -------
    Session
    """
    scene, capture, render = configs(scenario)
    for k, v in capture_overrides.items():
        setattr(capture, k, v)
    m = dict(scenario.get("motion") or {"kind": "free_hand"})
    kind = m.pop("kind", "free_hand")
    return simulate_motion(make_motion(kind, default_pose(), **m), duration_s, scene, capture, render)
