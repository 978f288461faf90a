"""Trilateration solvers (:mod:`.registry` names them), the error-bounded region and the uncertainty."""
