# Dynamic 6-DOF measurement (Niu et al. 2019, section 5.2.2, Table 4).
protocol: dynamic
format_version: 1
version: "1.0"
title: Dynamic 6-DOF measurement against a synchronized reference
description: >
  The rig moves by hand through the work volume and is tracked frame by frame. A 6-DOF probe's pose stream
  is synchronized (clock offset estimated, poses interpolated) and the per-DOF errors are evaluated.
parameters:
  duration_s: 20.0
  motion_model: constant_velocity
  sigma_px: null
  loss: robust              # robust: data snooping removes and counts outliers; or linear, huber, cauchy
  rpe_delta_s: 1.0            # relative pose error over 1 s
  confidence: 0.95
  max_offset_s: 0.5           # clock offset search range
  probe_rate_hz: 100.0        # synthetic reference stream
  probe_clock_offset_s: 0.02  # synthetic reference clock ahead of the rig's
  reference: auto             # probe (6-DOF stream), rotary_table or linear_rail (fitted motion), auto
limits:
  std_rx_deg: 0.03
  std_ry_deg: 0.03
  std_rz_deg: 0.03
  std_x_mm: 1.5
  std_y_mm: 1.5
  std_z_mm: 1.5
decision_rule: guarded
scenario:
  # In motion, spot centres are noisier than when still (blur, exposure timing): 1.8 px instead of 1.2 px.
  capture: {frame_rate_hz: 30.0, pixel_sigma_px: 1.8, exposure_s: 0.002, seed: 2020}
  motion: {kind: free_hand, amplitude_deg: 10.0, amplitude_mm: 300.0, seed: 3}
