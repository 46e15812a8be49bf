"""Still stations of the default rig and LED layout projected with OpenCV alone (cv2.projectPoints), the
cameras really moved (and, on request, really with other intrinsics) while the rig file stays nominal: data
the suite's simulator did not make, for the camera check and the recalibration."""

import numpy as np
import pandas as pd

from rigval.estimator.calibration.extrinsics import apply_changes


def opencv_capture(seed, changes, n_stations=8, n_frames=10, sigma_px=0.3, true_cameras=None,
                   true_xyz=None, scene=None):
    """Detections of ``n_stations`` still stations (yaw +-40 deg, tilt +-8 deg, +-600 mm), ``n_frames``
    each, projected by cv2.projectPoints with the cameras really changed by ``changes`` ({camera: (rx, ry, rz
    deg, dx, dy, dz mm)}, rig axes) and, where ``true_cameras`` ({camera: Camera}) says so, really having
    other intrinsics, the LEDs really at ``true_xyz`` ((N, 3) mm; default: as surveyed), while the rig and
    field returned are the stated ones; ``scene`` (default: the default scene) gives the rig and field, a
    fisheye camera projected by cv2.fisheye.projectPoints. Returns (rig, field, detections, stations,
    true changes (C, 6))."""
    import cv2
    from rigval.simulate.scene import default_pose, make_scene
    rng = np.random.default_rng(seed)
    scene = make_scene() if scene is None else scene
    rig, field = scene.rig, scene.control_field
    delta = np.zeros((rig.n_cameras, 6))
    for k, d in changes.items():
        delta[k] = d
    T_true = apply_changes(rig.T_rig_cam, delta)
    xyz = field.xyz if true_xyz is None else np.asarray(true_xyz, float)
    base = default_pose()
    rows, stations, frame = [], [], 0
    for s in range(n_stations):
        T = np.eye(4)
        yaw, tx, ty = np.radians(rng.uniform(-40, 40)), *np.radians(rng.uniform(-8, 8, 2))
        T[:3, :3] = cv2.Rodrigues(np.array([tx, ty, yaw]))[0] @ base[:3, :3]
        T[:3, 3] = base[:3, 3] + np.r_[rng.uniform(-600, 600, 2), rng.uniform(-200, 200)]
        stations.append({"station": f"S{s + 1}", "first_frame": frame, "last_frame": frame + n_frames - 1})
        for _ in range(n_frames):
            for k, cam in enumerate(rig.cameras):
                T_cam_world = np.linalg.inv(T_true[k]) @ np.linalg.inv(T)
                Xc = xyz @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
                front = Xc[:, 2] > 300.0
                if cam.lens_model == "equidistant":        # a fisheye's field: up to 60 deg off its axis
                    front[front] = np.hypot(*(Xc[front, :2] / Xc[front, 2:3]).T) < np.tan(np.radians(60.0))
                else:
                    front[front] = np.all(np.abs(Xc[front, :2] / Xc[front, 2:3]) < 0.45, axis=1)
                if not front.any():
                    continue
                true = (true_cameras or {}).get(k, cam)
                rvec = cv2.Rodrigues(T_cam_world[:3, :3])[0]
                if true.lens_model == "equidistant":
                    uv, _ = cv2.fisheye.projectPoints(xyz[front].reshape(-1, 1, 3), rvec, T_cam_world[:3, 3], true.K,
                                                      true.distortion)
                else:
                    uv, _ = cv2.projectPoints(xyz[front], rvec, T_cam_world[:3, 3], true.K, true.dist8)
                uv = uv.reshape(-1, 2) + rng.normal(0.0, sigma_px, (int(front.sum()), 2))
                inside = cam.in_image(uv, 2.0)                  # a fisheye's 60 deg reaches past its image
                rows += [(frame, frame / 10.0, rig.names[k], u, v, led)
                         for led, (u, v) in zip(field.ids[front][inside], uv[inside])]
            frame += 1
    det = pd.DataFrame(rows, columns=["frame", "time_s", "camera", "u_px", "v_px", "led_id"])
    return rig, field, det, pd.DataFrame(stations), delta


def swap_labels(det, stations, camera, station, picks=(0, 3)):
    """The detections with two LEDs' labels swapped in ``camera``'s spots at the ``station``-th station (the
    LEDs it saw there in places ``picks``): returns (detections, (LED a, LED b), (n,) bool the rows changed)."""
    st = stations.iloc[station]
    at = ((det["camera"] == camera) & det["frame"].between(st.first_frame, st.last_frame)).to_numpy()
    a, b = det.loc[at, "led_id"].unique()[list(picks)]
    is_a, is_b = at & (det["led_id"] == a).to_numpy(), at & (det["led_id"] == b).to_numpy()
    swapped = det.copy()
    swapped.loc[is_a, "led_id"], swapped.loc[is_b, "led_id"] = b, a
    return swapped, (a, b), is_a | is_b


def scipy_adjustment(rig, field, obs, T_world_rig0, free, intrinsic_camera=None):
    """The recalibration's least-squares problem solved by scipy.optimize.least_squares with cv2.projectPoints
    and a finite-difference Jacobian of stated sparsity: station poses (rotation vector on the left of the
    start, translation), the ``free`` cameras' changes (deg on the left of R_rig_cam, mm of the centre), the
    ``intrinsic_camera``'s fx, fy, cx, cy and every observed control point (observations with their survey
    sigmas). Returns (changes (C, 6), {name: value} of the intrinsics, points (N, 3), the weighted sum of
    squares at the solution)."""
    import cv2
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix
    S, C = len(T_world_rig0), rig.n_cameras
    leds = np.unique(obs.led)
    slot = {int(l): i for i, l in enumerate(leds)}
    n_pose, n_cam = 6 * S, 6 * len(free)
    n_intr = 4 if intrinsic_camera is not None else 0
    start = np.r_[np.zeros(n_pose + n_cam), [getattr(rig.cameras[intrinsic_camera], n) for n in ("fx", "fy", "cx", "cy")]
                  if n_intr else [], field.xyz[leds].ravel()]
    groups = [(s, c, np.flatnonzero((obs.station == s) & (obs.camera == c))) for s in range(S) for c in range(C)]
    groups = [g for g in groups if len(g[2])]

    def unpack(x):
        T = np.array(T_world_rig0, float, copy=True)
        for s in range(S):
            T[s, :3, :3] = cv2.Rodrigues(x[6 * s:6 * s + 3])[0] @ T_world_rig0[s, :3, :3]
            T[s, :3, 3] = T_world_rig0[s, :3, 3] + x[6 * s + 3:6 * s + 6]
        delta = np.zeros((C, 6))
        delta[list(free)] = x[n_pose:n_pose + n_cam].reshape(-1, 6)
        K_of = {c: rig.cameras[c].K.copy() for c in range(C)}
        if n_intr:
            fx, fy, cx, cy = x[n_pose + n_cam:n_pose + n_cam + 4]
            K_of[intrinsic_camera] = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
        return T, apply_changes(rig.T_rig_cam, delta), K_of, x[n_pose + n_cam + n_intr:].reshape(-1, 3)

    def residuals(x):
        T, T_rig_cam, K_of, X = unpack(x)
        out = np.empty((len(obs.uv), 2))
        for s, c, i in groups:
            T_cam_world = np.linalg.inv(T_rig_cam[c]) @ np.linalg.inv(T[s])
            pts = X[[slot[int(l)] for l in obs.led[i]]]
            uv, _ = cv2.projectPoints(pts, cv2.Rodrigues(T_cam_world[:3, :3])[0], T_cam_world[:3, 3], K_of[c],
                                      rig.cameras[c].dist8)
            out[i] = (obs.uv[i] - uv.reshape(-1, 2)) / obs.sigma[i, None]
        return np.r_[out.ravel(), ((field.xyz[leds] - X) / field.sigma[leds]).ravel()]

    m = len(obs.uv)
    sparsity = lil_matrix((2 * m + 3 * len(leds), len(start)), dtype=int)
    for j in range(m):
        rows = [2 * j, 2 * j + 1]
        cols = list(range(6 * obs.station[j], 6 * obs.station[j] + 6))
        if obs.camera[j] in free:
            k = list(free).index(obs.camera[j])
            cols += list(range(n_pose + 6 * k, n_pose + 6 * k + 6))
        if n_intr and obs.camera[j] == intrinsic_camera:
            cols += list(range(n_pose + n_cam, n_pose + n_cam + 4))
        p = n_pose + n_cam + n_intr + 3 * slot[int(obs.led[j])]
        cols += [p, p + 1, p + 2]
        for r in rows:
            sparsity[r, cols] = 1
    for i in range(3 * len(leds)):
        sparsity[2 * m + i, n_pose + n_cam + n_intr + i] = 1
    fit = least_squares(residuals, start, jac_sparsity=sparsity, x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12,
                        method="trf")
    _, T_rig_cam, K_of, X = unpack(fit.x)
    delta = np.zeros((C, 6))
    delta[list(free)] = fit.x[n_pose:n_pose + n_cam].reshape(-1, 6)
    intr = dict(zip(("fx", "fy", "cx", "cy"), fit.x[n_pose + n_cam:n_pose + n_cam + 4])) if n_intr else {}
    points = np.array(field.xyz, float, copy=True)
    points[leds] = X
    return delta, intr, points, 2.0 * float(fit.cost)
