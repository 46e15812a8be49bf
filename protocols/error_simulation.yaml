# Measurement error simulation (Niu et al. 2019, section 4).
protocol: error_simulation
format_version: 1
version: "1.0"
title: Measurement error simulation (Monte Carlo over error sources)
description: >
  Monte Carlo at the scenario's pose: image noise, control-point uncertainty and each camera's calibration
  uncertainty are applied one at a time and all together; the pose spread shows what each source costs.
parameters:
  trials: 400
  pixel_sigma_px: 1.2           # spot-centre noise
  control_sigma_mm: 0.05        # survey uncertainty per LED coordinate
  extrinsic_sigma_deg: 0.005    # per camera, per axis
  extrinsic_sigma_mm: 0.1
  focal_sigma_px: 0.5
  principal_point_sigma_px: 0.5
  seed: 4
limits:
  total_std_rotation_deg: 0.03
  total_std_position_mm: 1.5
decision_rule: guarded
scenario: {}
