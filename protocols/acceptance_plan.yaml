# The acceptance plan: the protocols a newly built rig must pass, and the report's fixed fields.
# Edit the laboratory and customer here (or pass --lab / --customer on the command line).
plan: acceptance
format_version: 1
version: "1.0"
title: Acceptance test of a multi-camera 6-DOF measurement rig
protocols: [static_repeatability, distance, operating_speed, dynamic, error_simulation]
laboratory:
  name: Example Metrology Laboratory
  address: 1 Calibration Road, Metrology Park
  accreditation: "none stated"
customer:
  name: Example customer
  address: ""
report:
  performed_by: ""
  checked_by: ""
  authorised_by: ""
