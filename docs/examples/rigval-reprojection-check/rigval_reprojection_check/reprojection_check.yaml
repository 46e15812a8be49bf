# Reprojection check: an example of a lab's own protocol, shipped as its own package.
protocol: reprojection_check
format_version: 1
version: "0.1"
title: Reprojection residual per camera
description: >
  The still rig is resected in every frame; the RMS reprojection residual of each camera, averaged over
  the frames, is compared with its limit (a camera whose calibration has drifted shows it first here).
parameters:
  sigma_px: null          # a-priori image sigma for the weights (null: unit weights)
limits:
  max_mean_rms_px: 2.0    # largest mean RMS reprojection residual of one camera, px
decision_rule: guarded
scenario:
  capture: {n_frames: 40, seed: 7}
