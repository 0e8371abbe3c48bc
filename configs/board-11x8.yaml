# An 11 x 8 inner-corner board (12 x 9 squares), e.g. the SouthEastleo stereo set.
# Its square size is not documented, so 1 "square" = 1 mm here: the intrinsics do
# not depend on it, only the translations in extrinsic_parameters do.
#
#   calib run --images ../shared/data/southeastleo-stereo-752x480/left --config configs/board-11x8.yaml

board:
  pattern: [11, 8]         # inner corners per row, per column
  square_size: 1 mm        # replace with your board's measured square

detector:
  method: subpixel-edge

calibration:
  backend: opencv
  model: pinhole
  coefficients: 5          # k1 k2 p1 p2 k3
  fix: [zero_tangent]      # small sensors rarely show tangential distortion worth fitting

output:
  formats: [opencv-yaml, ros-yaml, corners-vnl, json, report]   # also ROS camera_info.yaml
  camera_name: left
