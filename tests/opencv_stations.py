"""Still stations of the default rig and LED layout projected with OpenCV alone (cv2.projectPoints), the
cameras really moved (and, on request, really with other intrinsics) while the rig file stays nominal: data
the suite's simulator did not make, for the camera check and the recalibration."""

import numpy as np
import pandas as pd

from rigval.estimator.extrinsics import apply_changes


def opencv_capture(seed, changes, n_stations=8, n_frames=10, sigma_px=0.3, true_cameras=None,
                   true_xyz=None):
    """Detections of ``n_stations`` still stations (yaw +-40 deg, tilt +-8 deg, +-600 mm), ``n_frames``
    each, projected by cv2.projectPoints with the cameras really changed by ``changes`` ({camera: (rx, ry, rz
    deg, dx, dy, dz mm)}, rig axes) and, where ``true_cameras`` ({camera: Camera}) says so, really having
    other intrinsics, the LEDs really at ``true_xyz`` ((N, 3) mm; default: as surveyed), while the rig and
    field returned are the stated ones. Returns (rig, field, detections, stations,
    true changes (C, 6))."""
    import cv2
    from rigval.simulate.scene import default_pose, make_scene
    rng = np.random.default_rng(seed)
    scene = make_scene()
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
                front[front] = np.all(np.abs(Xc[front, :2] / Xc[front, 2:3]) < 0.45, axis=1)
                if not front.any():
                    continue
                true = (true_cameras or {}).get(k, cam)
                uv, _ = cv2.projectPoints(xyz[front], cv2.Rodrigues(T_cam_world[:3, :3])[0], T_cam_world[:3, 3],
                                          true.K, true.dist8)
                uv = uv.reshape(-1, 2) + rng.normal(0.0, sigma_px, (int(front.sum()), 2))
                rows += [(frame, frame / 10.0, rig.names[k], u, v, led) for led, (u, v) in zip(field.ids[front], uv)]
            frame += 1
    det = pd.DataFrame(rows, columns=["frame", "time_s", "camera", "u_px", "v_px", "led_id"])
    return rig, field, det, pd.DataFrame(stations), delta
