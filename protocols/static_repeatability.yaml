# Static repeatability (Niu et al. 2019, section 5.1.1, Table 1).
# A lab edits the limits and parameters here; the code does not need to change.
protocol: static_repeatability
format_version: 1
version: "1.0"
title: Static repeatability
description: >
  The rig stands still at one pose; every frame is resected with the whole rig and with each camera alone.
  The sample standard deviation of each DOF is compared with its limit; each camera's mean pose is compared
  with the rig's.
parameters:
  sigma_px: null          # a-priori image sigma for the weights (null: unit weights)
  loss: robust            # robust: data snooping removes and counts outliers; or linear, huber, cauchy
  confidence: 0.95        # confidence level of the intervals
  single_camera: true     # also resect each camera alone
limits:                   # maximum standard deviation per DOF (deg, mm)
  rig_std_rx_deg: 0.02
  rig_std_ry_deg: 0.02
  rig_std_rz_deg: 0.02
  rig_std_x_mm: 1.0
  rig_std_y_mm: 1.0
  rig_std_z_mm: 1.0
  camera_offset_deg: 0.05     # largest rotation offset of one camera's mean pose from the rig's
  camera_offset_mm: 5.0       # largest position offset
  camera_outliers_percent: 5.0  # largest share of one camera's observations rejected by the outlier test
decision_rule: guarded
scenario:                 # the synthetic session used when no session is given
  capture: {n_frames: 200, seed: 2019}
