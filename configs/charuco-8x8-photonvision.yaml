# The ChArUco board of ../shared/data/photonvision-lifecam1280-charuco8x8 (see its SOURCE.md):
# 8 x 8 squares of 1 in (7 x 7 = 49 chessboard corners), 0.75 in DICT_4X4_1000 markers, new layout.
board:
  type: charuco
  squares: [8, 8]
  square_size: 25.4 mm
  marker_size: 19.05 mm
  dictionary: DICT_4X4_1000
  legacy_pattern: false
# The lens model, chosen by leave-one-view-out cross-validation on these 16 photos
# (`uv run python benchmarks/charuco_real.py --models all`, table in benchmarks/results/charuco.md):
# OpenCV's 5 coefficients.  No model tried has a hold-out error lower than this one in the paired
# sign test (p < 0.05), with either OpenCV's or calib's corners: 8, 12 and 14 coefficients, mrcal's
# OPENCV5/8/12 and OPENCV8 with the board warp are within 0.005 px of it (0.2171-0.2223 px with calib's
# corners, against 0.2182); 4 coefficients is worse with both corner sets and mrcal's splined models
# with calib's (p = 0.02).  The floor is not the lens: see residual_structure in that table.
calibration:
  backend: opencv
  coefficients: 5
# The board's geometry, chosen by the same cross-validation (`uv run python benchmarks/charuco_real.py`,
# board_geometry_table; benchmarks/results/charuco.md): the board is shown on a screen, so its squares are
# whole screen pixels wide and each column of corners has its own x and each row its own y.  Fitting them
# with the camera (columns_rows: 10 numbers, each axis's mean and spacing nominal) lowers the hold-out in
# the paired sign test with both corner sets: calib's 0.2182 -> 0.1989 px (15 of 16 views lower, p = 0.0005),
# OpenCV's 0.2696 -> 0.2611 px (13 of 16, p = 0.02); calib / OpenCV 0.809 -> 0.762.
  board_geometry: columns_rows
