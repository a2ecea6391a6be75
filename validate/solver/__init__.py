"""omnisynth.validate.solver: our bundle adjustment (jacobians, bundle, calibration) and its
projection uncertainty."""
