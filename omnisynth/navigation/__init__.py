"""Teach and repeat along a visual route (Courbon et al. 2007, Section V), in simulation.

Learning: the teach path (navigation.robot segments) is driven and a view rendered every
``teach_step`` metres; a key image is kept every ``key_spacing`` metres of it (the rule). The
views are written as an omnisynth dataset (``memory/``, with their poses and the posters'
corners); dataset.json's ``key_images`` lists the frames kept as key images.

Navigation: the robot starts off the route (a lateral offset and a heading error from the first
key image) and drives at constant speed V towards key image 2, 3, ... At every control step:

1. the current fisheye view is rendered (at ``step_resolution``; it is kept for the video);
2. the posters' corners in the current view are matched to those of the key image by poster
   and corner index (the tracker: analytic corners of the current pose plus Gaussian noise of
   ``point_noise_px``, the same model for the key image's corners, see the note below);
3. both sets are lifted to the sphere with the calibration (the truth or a file), the corners
   on the plane holding most of them are kept (posters on the floor, or on one wall), and the
   homography between them is estimated and decomposed (validate.motion); that plane's normal
   and distance from the key camera are known from the learning step (:func:`.loop.poster_planes`),
   so the decomposition's t / d gives the current camera's centre c in the key frame;
4. lateral error y = c_x (positive to the right of the key's line), angular error
   theta = heading of the current camera relative to the key's, from R;
5. control law (the paper's): omega = -V cos^3(theta) Kp y - |V cos^3(theta)| Kd tan(theta);
   the unicycle moves exactly (navigation.robot.step_unicycle) for dt seconds.

Switching rule: the next key image is taken when the estimated longitudinal position of the
robot in the current key's frame reaches -V dt / 2 (the key is reached within half a step).
The true y and theta at that moment are the per-key errors.

If fewer than ``min_points`` corners of the key image are matched, the run stops with a clear
message and keeps the trajectory so far; it never continues on a wrong estimate.

Note on the tracker: by default the corners are the exact projections of the posters' known
corners plus noise (:class:`Tracker`), not OpenCV detections: seen by a level camera 0.4 m above
the floor, a poster 1-2 m ahead is squeezed to a few pixels vertically, and OpenCV finds only
the nearest one, so a key image and the views approaching it share no detected poster.
:class:`DetectingTracker` (``--tracker detected``) runs the detector on every rendered full-size
view; ``scenes/navigation_wall.toml`` (posters on a side wall, the lens on a 1280x960 sensor)
is the scene it follows. With the floor posters it stops at once with "key image 2 lost". The
images are always rendered, for the record and the video.
"""

from omnisynth.navigation.loop import NavigationResult, StepRecord, navigate
from omnisynth.navigation.spec import NavigationSpec, load_navigation_spec
from omnisynth.navigation.trackers import DetectingTracker, SimulatedTracker, Tracker

__all__ = ["DetectingTracker", "NavigationResult", "NavigationSpec", "SimulatedTracker",
           "StepRecord", "Tracker", "load_navigation_spec", "navigate"]
