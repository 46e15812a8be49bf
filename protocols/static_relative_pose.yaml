# Static relative pose against a 6-DOF reference (after the static pose tests of ASTM E2919).
# A lab edits the limits, the stations and the scenario here; the code does not need to change.
protocol: static_relative_pose
format_version: 1
version: "1.0"
title: Static relative pose against a 6-DOF reference
description: >
  The still rig stands at several stations over the work volume, a 6-DOF probe on it measured by a laser
  tracker at each. For every pair of stations the rig's relative pose is compared with the reference's:
  rotation (deg) and translation (mm) per axis, with their uncertainty, against the limits.
parameters:
  n_stations: 6             # synthetic scenario: stations over the volume
  frames_per_station: 200
  spread_mm: 1500.0         # stations spread over this box width (height: 0.3 of it)
  spread_deg: 25.0          # turns about the vertical within this range (a third about the horizontal axes)
  seed: 5                   # placement of the synthetic stations and the probe's errors
  sigma_px: null            # a-priori image sigma (null: unit weights)
  loss: robust
limits:
  max_rotation_error_deg: 0.015     # per axis, every station pair
  max_translation_error_mm: 0.15    # per axis, every station pair
decision_rule: guarded
scenario:                 # spot centres at 0.3 px (the spot fit on real images: 0.05-0.3 px)
  capture: {seed: 2019, pixel_sigma_px: 0.3}
  reference:
    probe: {u_position_mm: 0.01, u_rotation_deg: 0.001}   # the probe's stated u per axis, averaged over the station
