"""The names of the resection's losses, in a module light enough for the command line to import."""

from ...vocabulary import Vocabulary


class Loss(Vocabulary):
    """The resection's losses: the robust default (least squares with data snooping), or one fit with one loss."""
    ROBUST = "robust"
    LINEAR = "linear"
    HUBER = "huber"
    CAUCHY = "cauchy"


#: one fit with this loss: its code in the compiled solver
LOSSES = {Loss.LINEAR: 0, Loss.HUBER: 1, Loss.CAUCHY: 2}
ROBUST = Loss.ROBUST
#: Values of ``resect(loss=...)``.
LOSS_CHOICES = tuple(Loss)
