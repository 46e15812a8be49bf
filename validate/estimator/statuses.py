"""How a resection ended and what the tracker did in a frame: the ``status`` of pose and track rows, in a module
light enough for the command line and the protocols to import."""

from ..vocabulary import Vocabulary


class ResectionStatus(Vocabulary):
    """How a resection ended (the ``status`` of a pose row; docs/formats.md)."""
    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    TOO_FEW_POINTS = "too_few_points"
    DEGENERATE = "degenerate"
    NO_INITIAL_POSE = "no_initial_pose"
    SINGULAR = "singular"              # the normal matrix could not be solved during the iterations
    DAMPED_OUT = "damped_out"          # no damped step lowered the cost any more
    INCONSISTENT = "inconsistent"      # the variance-factor test failed, or no consistent majority


(STATUS_CONVERGED, STATUS_MAX_ITERATIONS, STATUS_TOO_FEW_POINTS, STATUS_DEGENERATE, STATUS_NO_INITIAL_POSE,
 STATUS_SINGULAR, STATUS_DAMPED_OUT, STATUS_INCONSISTENT) = ResectionStatus


class TrackStatus(Vocabulary):
    """What the tracker did in a frame (the ``status`` of a track row)."""
    TRACKED = "tracked"
    INITIALIZED = "initialized"
    REINITIALIZED = "reinitialized"
    LOST = "lost"


STATUS_TRACKED, STATUS_INITIALIZED, STATUS_REINITIALIZED, STATUS_LOST = STATUSES = tuple(TrackStatus)
