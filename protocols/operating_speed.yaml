# Operating speed (Niu et al. 2019, section 5.2.1, Table 3).
protocol: operating_speed
format_version: 1
version: "1.0"
title: Operating speed (feature correspondence at speed)
description: >
  The rig turns on a rotary table at each angular velocity of the sweep. Frames with a wrong
  correspondence are counted with and without motion prediction, with lost frames and the processing rate.
parameters:
  angular_velocities_deg_s: [5.0, 10.0, 20.0, 30.0, 40.0, 50.0]
  duration_s: 6.0               # per speed, from rest
  acceleration_deg_s2: 100.0    # the table's run-up
  axis_offset_mm: 300.0         # rig origin 300 mm from the table axis
  ratio: 0.5                    # ratio-test threshold of the correspondence
  rated_speed_deg_s: 20.0       # the rig must track without mismatches up to this speed
  timing_repeats: 5             # timed runs after a warm-up; the rate is their median
limits:
  max_mismatched_frames: 0
  # The processing rate depends on the computer as much as on the rig: it is reported (median and spread,
  # with the computer named) and judged only when a lab sets a number here, e.g. 100 (frames/s).
  min_frames_per_second: null
decision_rule: guarded
scenario:
  # 5 frames/s: the image motion per frame at 50 deg/s (about 350 px) is of the order of the spacing of
  # neighbouring LEDs in the image, as in the paper's experiment.
  capture: {frame_rate_hz: 5.0, pixel_sigma_px: 0.3, time_jitter_s: 0.001, seed: 2019}
