"""Exports of a dataset folder into the files other tools read (one module per format).

=========  ===================================================================================
euroc      the ASL / EuRoC folder (``mav0/cam0/data/<t_ns>.png``, ``data.csv``,
           ``sensor.yaml``, ``state_groundtruth_estimate0/data.csv``): Kalibr's bag creator
           and basalt read it
rosbag     a ROS1 bag, ``sensor_msgs/Image`` (mono8) on ``/cam0/image_raw``, written with the
           pure-Python ``rosbags`` package: Kalibr reads it
kalibr     Kalibr's target YAML (AprilGrid or checkerboard) and the true camera's camchain
basalt     basalt's aprilgrid JSON and the true camera as its calibration.json
mrcal      the images and a ``corners.vnl`` (detected or exact corners) for
           ``mrcal-calibrate-cameras``
=========  ===================================================================================

A rig (dataset.json's ``rig``) is exported whole: ``mav0/camK`` per camera, one topic
``/camK/image_raw`` per camera, a camchain and a calibration.json of every camera with its
pose; mrcal's export takes a one-camera dataset and refuses a rig.

Every export is written into a staging folder beside ``--out`` and renamed into place when it
is complete (``omnisynth.exports.staging``), and writes a ``README.txt`` with the command the
tool takes on it and how to bring its result back to ``omnisynth validate``.
"""

from __future__ import annotations

from omnisynth.exports import euroc, mrcal, rosbag, tools

FORMATS = {"euroc": euroc.export, "rosbag": rosbag.export, "kalibr": tools.export_kalibr,
           "basalt": tools.export_basalt, "mrcal": mrcal.export}
"""Format name -> export(dataset, out_folder, timing) writing the files into ``out_folder``."""
