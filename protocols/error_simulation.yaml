# Measurement error simulation (Niu et al. 2019, section 4).
protocol: error_simulation
format_version: 1
version: "1.1"
title: Measurement error simulation (Monte Carlo over error sources)
description: >
  Monte Carlo at the scenario's pose (with captured sessions, the static session's first station): image noise,
  control-point uncertainty and each camera's calibration uncertainty are applied one at a time and all
  together; the pose spread shows what each source costs. Each source is sized by what the lab states (the
  spots' sigmas, rig.yaml's covariances, control_field.csv's sigma) or a still capture measured; the values
  below only where neither says anything, and the report names each such source as assumed.
parameters:                     # defaults for the sources the lab states nothing about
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
