# OpenCV's classic sample board: 10 x 7 squares of 30 mm, i.e. 9 x 6 inner corners
# (the board of samples/data/left*.jpg).  Every key below is optional except
# board; the values shown are the defaults.
#
#   calib run --images photos/ --config configs/opencv-9x6-30mm.yaml --out out/

board:
  pattern: [9, 6]          # inner corners per row, per column (OpenCV patternSize)
  square_size: 30 mm       # side of one square, with its unit: mm, cm, m or in

images:
  size_mismatch: error     # error: stop and name the odd images; skip: leave them out

detector:
  method: subpixel-edge    # subpixel-edge | paper | opencv | sb | harris
  coarse: classic          # board finder for the grid order: classic (findChessboardCorners) | sb
  half_window: null        # refinement half window in px; null = from the local square size
  flags: null              # board-finder flags, e.g. [adaptive_thresh, normalize_image]

calibration:
  backend: opencv          # opencv | mrcal
  model: pinhole           # pinhole | fisheye (OpenCV); with mrcal also LENSMODEL_... names
  coefficients: 5          # pinhole: 4, 5, 8, 12 or 14 distortion coefficients
  fix: []                  # held fixed: principal_point, aspect_ratio, zero_tangent, k1..k6,
                           #   s1s2s3s4, tauxy (fisheye: principal_point, k1..k4)
  min_views: 3             # fewest usable views to calibrate from
  outliers:
    enabled: true
    corner_threshold: 4.0  # corner residual > 4 robust sigmas -> outlier corner
    view_threshold: 3.0    # view RMS > 3 x median view RMS -> rejected view
    min_corner_fraction: 0.5  # view keeping < 50 % of its corners -> rejected view
    max_iterations: 10     # solve-and-reject rounds

output:
  formats: auto            # auto = opencv-yaml, corners-vnl, json, report (+ cameramodel with mrcal);
                           # or a list of: opencv-yaml, ros-yaml, cameramodel, corners-vnl, json, report
  camera_name: camera      # camera_name in camera_info.yaml (ros-yaml)
