"""``omnisynth-photometric``: calibration by inverse rendering, a corner calibration refined
against the images themselves.

``fit`` (the model and its Levenberg-Marquardt), ``plane_render`` (rays onto the board, with
Jacobians), ``board_albedo`` (the printed pattern, blurred), ``run`` (on a dataset: images,
response, start, coarse-to-fine schedule) and ``report`` (the comparison with its start).
"""

from omnisynth.validate.calibrators.base import Calibrator
from omnisynth.validate.calibrators.photometric import report, run

CALIBRATORS = (
    Calibrator(run.NAME, "a corner calibration refined against the images (inverse "
               "rendering)", run.calibrate, needs_images=True, start=run.start_of,
               report_key="photometric", summarise=report.summarise,
               markdown=report.markdown_section),
)
