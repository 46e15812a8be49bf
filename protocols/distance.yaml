# Distance against a laser tracker (Niu et al. 2019, section 5.1.2, Table 2), after the length
# measurement error of VDI/VDE 2634 Part 1.
protocol: distance
format_version: 1
version: "2.1"
title: Length measurement error against a laser tracker
description: >
  The rig is moved by about 900 mm between pairs of still stations spread over the volume. The
  displacement of the SMR in its nest on the rig, from the rig's poses and the nest's stated calibration
  (session.yaml smr_nest, determined apart from this test), is compared with the laser tracker's. Each
  length error is judged against the MPE A + L/K with its expanded uncertainty; the field's scale against
  the tracker against its limit; and the registration of the rig to the tracker with the stated lever arm
  must be consistent with the stated uncertainties (chi-square tests), or the rig does not conform.
parameters:
  n_lengths: 9              # test lengths (pairs of stations)
  length_mm: 900.0          # nominal test length
  frames_per_station: 300   # still frames averaged at each station
  spread_mm: 1200.0         # stations spread over this width of the volume (synthetic scenario)
  seed: 7                   # placement of the synthetic stations
  sigma_px: null            # a-priori image sigma (null: unit weights)
  loss: robust            # robust: data snooping removes and counts outliers; or linear, huber, cauchy
  fit_every: 2              # register on every 2nd station, hold the others out
  confidence: 0.95
  consistency_alpha: 0.01   # significance level of the registration's chi-square tests
limits:
  mpe_a_mm: 0.1             # MPE = A + L/K: 0.1 mm + L/5000 (0.28 mm at 900 mm)
  mpe_k: 5000
  scale_ppm: 150            # |scale of the field against the tracker - 1|: 150 ppm is 0.135 mm at 900 mm
  # a camera turned or shifted against the rig file (the camera check on the stations): a turn of 0.02 deg
  # moves a length by about the MPE of 0.28 mm at 900 mm; recalibrate such a camera (rigval recalibrate)
  camera_turn_deg: 0.01
  camera_shift_mm: 0.5
decision_rule: guarded
scenario:
  capture: {seed: 2019}
  reference:
    laser_tracker: {maker: Example, model: LT-1, serial: LT0001, certificate: CAL-LT-0001,
                    due_date: "2027-12-31", ranging_mpe_um: [10.0, 0.3], transverse_mpe_um: [15.0, 6.0]}
    smr_nest: {u_mm: 0.01, error_mm: [0.0, 0.0, 0.0]}   # the nest's stated calibration and an injected error
