# The ChArUco board of ../shared/data/photonvision-lifecam1280-charuco8x8 (see its SOURCE.md):
# 8 x 8 squares of 1 in (7 x 7 = 49 chessboard corners), 0.75 in DICT_4X4_1000 markers, new layout.
board:
  type: charuco
  squares: [8, 8]
  square_size: 25.4 mm
  marker_size: 19.05 mm
  dictionary: DICT_4X4_1000
  legacy_pattern: false
calibration:
  backend: opencv
  coefficients: 5
