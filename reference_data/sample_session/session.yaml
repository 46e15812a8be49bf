format: rigval-session
format_version: 1
session_id: SIM-static-2019
rig_serial: SIM-RIG-0001
site: synthetic room
operator: simulator
description: synthetic static capture
instruments: []
environment:
  temperature_C: 20.0
  humidity_percent: 45.0
synthetic:
  scene:
    room_mm:
    - 10000.0
    - 8000.0
    - 4000.0
    led_spacing_mm: 1300.0
    led_jitter_mm: 150.0
    led_wall_heights_mm:
    - 600.0
    - 3600.0
    led_max_view_angle_deg: 75.0
    led_sigma_mm: 0.02
    n_cameras: 4
    image_size:
    - 2448
    - 2048
    focal_px: 2000.0
    distortion:
    - -0.08
    - 0.05
    - 0.0002
    - -0.0001
    - 0.0
    camera_tilt_deg: 25.0
    rig_radius_mm: 120.0
    max_range_mm: 9000.0
    seed: 7
  capture:
    n_frames: 10
    frame_rate_hz: 30.0
    pixel_sigma_px: 1.2
    dropout_probability: 0.02
    spurious_per_camera: 0.5
    labelled: true
    render_frames: 1
    control_field_scale_ppm: 0.0
    control_field_error_mm: 0.0
    extrinsic_error: {}
    exposure_s: 0.002
    time_jitter_s: 0.0
    occlusions: []
    seed: 2019
  render:
    bit_depth: 8
    background_dn: 12.0
    background_gradient_dn: 6.0
    read_noise_dn: 1.5
    gain_e_per_dn: 4.0
    spot_sigma_px: 1.3
    spot_peak_dn: 160.0
    spot_peak_spread: 0.25
    motion_samples: 9
files:
  rig: rig.yaml
  control_field: control_field.csv
  detections: detections.csv
  images: images
  frames: frames.csv
  ground_truth: ground_truth
