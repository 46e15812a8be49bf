# The acceptance plan: the protocols a newly built rig must pass, and the report's fixed fields.
# Edit the laboratory and customer here (or pass --lab / --customer on the command line).
plan: acceptance
format_version: 1
version: "1.0"
title: Acceptance test of a multi-camera 6-DOF measurement rig
protocols: [static_repeatability, distance, operating_speed, dynamic, error_simulation]
# report: a prediction (the error simulation) is a design check reported apart; the statement of conformity rests
# on the measured protocols alone (ISO/IEC 17025 7.8.6). decide: predictions count too, and the report says so.
predictions: report
laboratory:
  name: Example Metrology Laboratory
  address: 1 Calibration Road, Metrology Park
  # the accreditation body, number and scope, or "not accredited"
  accreditation: "not accredited"
customer:
  name: Example customer
  address: 2 Assembly Hall, Factory Lane
# the item as received: description, maker, model (the serial and cameras come from the rig file)
item:
  description: multi-camera 6-DOF measurement rig
  maker: ""
  model: ""
  received: ""          # date of receipt (ISO); --received on the command line
  condition: ""         # condition on receipt
sampling: "not applicable: the whole rig is the item tested; no sample was drawn"
# the signatories (a name, or {name: ..., function: ...}); --performed-by / --checked-by / --authorised-by
report:
  performed_by: {name: "", function: "test engineer"}
  checked_by: {name: "", function: "reviewer"}
  authorised_by: {name: "", function: "head of laboratory"}
