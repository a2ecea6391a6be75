"""omnisynth.validate.solver.calibration."""
