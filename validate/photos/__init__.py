"""Calibration from real photographs: ``omnisynth calibrate`` and ``omnisynth twin``.

A folder of real images of a board has no truth. This room turns it into what the rest of
validate/ works on (views of observed corners, :class:`omnisynth.validate.records.View`),
runs the registry's calibrators on them and reports what can be known without a truth
(residuals, coverage, predicted uncertainty, agreement between calibrators); the twin renders
the same session again with the recovered camera and poses, so that the error of *this*
setup can be measured where the truth is known.

``images`` (which files, read as 8-bit grey), ``target_file`` (the board: a Kalibr target
YAML or our ``[[targets]]`` TOML), ``image_circle`` (the fisheye's lit disc), ``detect``
(corners without a truth to order them by), ``records`` (what a session produced),
``session`` (the calibration, end to end),
``agreement`` (calibrators compared where the corners were), ``report`` (report.md, plots),
``twin`` (the rendered twin and its true error).
"""
