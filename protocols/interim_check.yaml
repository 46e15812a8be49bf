# Interim check between calibrations: a short repeatability burst and a few test lengths, judged by the
# limits of protocols/static_repeatability.yaml and protocols/distance.yaml and compared with the accepted
# baseline in the run history.
protocol: interim_check
format_version: 1
version: "1.0"
title: Interim check against the accepted baseline
description: >
  A repeatability burst and three test lengths. Each metric is compared with the accepted baseline: the
  change, its uncertainty and whether it is significant (two-sided, family-wise alpha with Bonferroni's
  correction over the metrics compared).
parameters:
  repeatability_frames: 100
  n_lengths: 3
  frames_per_station: 150
  alpha: 0.01               # family-wise false-alarm probability of one check
limits: {}
decision_rule: guarded
scenario:
  capture: {seed: 2019}
