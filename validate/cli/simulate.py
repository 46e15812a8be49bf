"""``rigval simulate``: write a synthetic session folder (static or moving rig)."""

from __future__ import annotations

import argparse
import sys

from .common import COUNT, EXIT_INPUT, EXIT_OK, NON_NEGATIVE, NON_NEGATIVE_INT, POSITIVE, RATIO, output_args


def _sigma_pair(text: str) -> tuple:
    try:
        pair = tuple(float(x) for x in text.split(","))
    except ValueError:
        pair = ()
    if len(pair) != 2 or not all(0.3 <= x <= 50.0 for x in pair):
        raise argparse.ArgumentTypeError(f"{text!r}: expected two sigmas in px, 0.3 to 50, as RADIAL,TANGENTIAL "
                                         "(e.g. 2.0,1.6)")
    return pair


def _hand(text: str) -> dict:
    camera, _, rest = text.partition(":")
    try:
        first, frames = (int(x) for x in rest.split(":"))
        if not camera or first < 0 or frames < 1:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected CAMERA:FIRST:FRAMES, a camera name (or 'all'), the "
                                         "first frame >= 0 and a count >= 1 (e.g. cam0:10:5)") from None
    return {"camera": camera, "first_frame": first, "n_frames": frames}


def add_parser(sub) -> None:
    s = sub.add_parser("simulate", help="write a synthetic session folder (static or moving rig)",
                       description="Write a synthetic capture of the default scenario (4 cameras, LEDs "
                                   "on walls and ceiling) as a session folder, ground truth beside it.",
                       epilog="Example: rigval simulate out/rotary --motion rotary_table --omega 40 --frames 300")
    s.add_argument("out", help="session folder to create")
    s.add_argument("--frames", type=COUNT, default=100, help="frames (default 100)")
    s.add_argument("--render", type=NON_NEGATIVE_INT, default=0, help="render images for the first N frames (default 0)")
    s.add_argument("--spurious", type=NON_NEGATIVE, default=0.0, help="mean false spots per camera and frame")
    s.add_argument("--unlabelled", action="store_true", help="write detections without LED ids")
    s.add_argument("--motion", default="static",
                   choices=["static", "rotary_table", "linear_rail", "free_hand", "vibration"],
                   help="rig motion (default static)")
    s.add_argument("--omega", type=float, default=30.0, help="rotary table speed, deg/s (default 30)")
    s.add_argument("--rate", type=POSITIVE, default=30.0, help="frame rate, Hz (default 30)")
    s.add_argument("--seed", type=int, default=2019, help="random seed (default 2019)")
    s.add_argument("--background-gradient-dn", type=NON_NEGATIVE, default=None, metavar="DN",
                   help="rendered images: the ambient light's ramp across the frame, peak to peak (default 6 DN; "
                        "a hall with windows: 200)")
    s.add_argument("--ghosts", type=RATIO, default=None, metavar="FRACTION",
                   help="rendered images: the share of spots with a lens reflection beside them, 3 px away at 40 %% "
                        "of their brightness (default 0)")
    s.add_argument("--hot-pixels", type=NON_NEGATIVE_INT, default=0, metavar="N",
                   help="rendered images: N hot pixels per camera, stuck at a quarter to full scale (default 0)")
    s.add_argument("--corner-psf", type=_sigma_pair, default=None, metavar="RADIAL,TANGENTIAL",
                   help="rendered images: the PSF's sigmas in the image corners, px, along and across the radius; "
                        "it widens from the centre's 1.3 px with the radius squared (a wide lens: 2.0,1.6)")
    s.add_argument("--hand", type=_hand, action="append", metavar="CAMERA:FIRST:FRAMES",
                   help="a hand in front of camera CAMERA (or 'all') from frame FIRST for FRAMES frames: its spots "
                        "hidden, its rendered images lit by the hand (repeatable)")
    s.add_argument("--dead-led", action="append", metavar="LED",
                   help="an LED of the field that never lights (dead or covered): the capture has no spot of it "
                        "(repeatable)")
    output_args(s, "replace an existing folder", None)
    s.set_defaults(func=run)


def run(args) -> int:
    """Write a synthetic session folder of a static or moving rig (``rigval simulate``)."""
    from ..io.session import write_session
    from ..simulate.capture import CaptureConfig, simulate_static
    from ..simulate.capture import simulate_motion
    from ..simulate.motion import make_motion
    from ..simulate.scene import SceneConfig, default_pose, make_scene
    from ..simulate.render import RenderConfig
    cfg = CaptureConfig(n_frames=args.frames, render_frames=args.render, seed=args.seed, frame_rate_hz=args.rate,
                        spurious_per_camera=args.spurious, labelled=not args.unlabelled,
                        dead_leds=list(args.dead_led or []), occlusions=list(args.hand or []))
    render = RenderConfig(**({"background_gradient_dn": args.background_gradient_dn}
                             if args.background_gradient_dn is not None else {}),
                          **({"ghost_fraction": args.ghosts} if args.ghosts is not None else {}),
                          hot_pixels=args.hot_pixels,
                          **(dict(zip(("corner_sigma_radial_px", "corner_sigma_tangential_px"), args.corner_psf))
                             if args.corner_psf else {}))
    scene = make_scene(SceneConfig())
    cameras, leds = [c.name for c in scene.rig.cameras], set(scene.control_field.ids.astype(str))
    unknown = [f"--hand {h['camera']}" for h in cfg.occlusions if h["camera"] not in cameras + ["all"]] + \
        [f"--dead-led {led}" for led in cfg.dead_leds if led not in leds]
    if unknown:
        print(f"rigval simulate: {', '.join(unknown)} names nothing of the scenario; expected a camera of "
              f"{', '.join(cameras)} (or 'all') and an LED of its field ({min(leds)} to {max(leds)})", file=sys.stderr)
        return EXIT_INPUT
    if args.motion == "static":
        session = simulate_static(scene, cfg=cfg, render=render)
    else:
        params = {"omega_deg_s": args.omega} if args.motion == "rotary_table" else {}
        session = simulate_motion(make_motion(args.motion, default_pose(), **params), args.frames / args.rate,
                                  scene, cfg=cfg, render=render)
    if args.unlabelled:                     # a coarse prior pose, as an operator would give it
        import numpy as np
        from ..geometry.transforms import matrix_to_quaternion, perturb_pose
        T = perturb_pose(default_pose(), np.r_[np.radians([1.0, -1.0, 2.0]), [40.0, -30.0, 20.0]])
        q = matrix_to_quaternion(T[:3, :3])
        session.metadata["prior_pose"] = {"x_mm": float(T[0, 3]), "y_mm": float(T[1, 3]), "z_mm": float(T[2, 3]),
                                          "qx": float(q[0]), "qy": float(q[1]), "qz": float(q[2]),
                                          "qw": float(q[3]), "tolerance_mm": 100.0, "tolerance_deg": 5.0}
    try:
        write_session(args.out, session, overwrite=args.force)
    except FileExistsError as exc:
        print(f"rigval simulate: {exc} (use --force to replace it)", file=sys.stderr)
        return EXIT_INPUT
    print(f"wrote synthetic session {args.out}: {len(session.detections)} detections, "
          f"{len(session.images)} images")
    return EXIT_OK
