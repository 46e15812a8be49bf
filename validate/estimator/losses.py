"""The names of the resection's losses, in a module light enough for the command line to import."""

LOSSES = {"linear": 0, "huber": 1, "cauchy": 2}      # one fit with this loss (its code in the compiled solver)
ROBUST = "robust"
#: Values of ``resect(loss=...)``: the robust default, or one fit with one loss.
LOSS_CHOICES = (ROBUST,) + tuple(LOSSES)
