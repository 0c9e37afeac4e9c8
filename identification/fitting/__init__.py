"""The fitter: options, the one constraint layer, the residual problem, the optimisers, the
driver (stages, checkpoints, resume), uncertainty and intervals, profiles, residual diagnostics,
the result and its fit.json, and the Fisher information of planned experiments.

Private modules; the public names are re-exported by ``identification``."""
