"""omnisynth.validate.motion: camera motion from two views of a plane (homography) and the
paper's Table III (table3)."""
