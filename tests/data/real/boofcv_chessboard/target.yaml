# Kalibr checkerboard target for the BoofCV fisheye chessboard photographs
# (lessthanoptimal/BoofCV-Data, example/calibration/fisheye/chessboard/; see ATTRIBUTION.md).
#
# Field names and meaning are Kalibr's own (ethz-asl/kalibr):
# - aslam_offline_calibration/kalibr/python/kalibr_common/ConfigReader.py,
#   CalibrationTargetParameters.getTargetParams: target_type 'checkerboard' reads
#   targetRows, targetCols (int >= 3) and rowSpacingMeters, colSpacingMeters (float > 0);
# - aslam_cv/aslam_cameras/src/GridCalibrationTargetCheckerboard.cpp: rows and cols are
#   "number of internal corners", and the detector calls
#   cv::findChessboardCorners(image, cv::Size(cols(), rows()), ...), so targetCols is
#   OpenCV's patternSize width and targetRows its height.
#
# The board has 7 rows x 5 columns of squares (BoofCV's calibration_target.yaml: numRows 7,
# numCols 5), that is 6 x 4 inner corners. OpenCV 5.1 findChessboardCornersSB(gray, (4, 6),
# CALIB_CB_EXHAUSTIVE | CALIB_CB_ACCURACY) finds it in 24 of the 26 images (not 20.jpg,
# 21.jpg); on 1.jpg the first 4 corners run left to right (+33.6 px in x per corner) and
# the next row starts 29 px lower: 4 corners per row, 6 rows.
#
# The square size is NOT documented by the source (BoofCV's file says shapeSize 1.0 without
# a unit; its example code uses 30, PyBoof's 0.3). 0.03 m is an assumption: it sets only
# the scale of the board poses, never the intrinsics.
target_type: 'checkerboard'
targetCols: 4
targetRows: 6
rowSpacingMeters: 0.03
colSpacingMeters: 0.03
