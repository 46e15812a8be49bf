"""The estimator, in rooms by idea: :mod:`.image` (images to spots), :mod:`.pose` (pose solvers),
:mod:`.tracking` (prediction, correspondence, acquisition, the tracker) and :mod:`.calibration` (the adjustment
of the rig's cameras); :mod:`.dense` (small dense linear algebra) and :mod:`.statuses` serve them all."""
