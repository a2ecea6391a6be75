"""omnisynth.validate.motion.homography."""
