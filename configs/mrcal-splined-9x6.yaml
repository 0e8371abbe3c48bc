# The mrcal backend with a splined stereographic model: a rich, non-parametric
# lens model for wide or unusual lenses.  It cannot be written as OpenCV K +
# distortion, so the result is camera.cameramodel (read it with mrcal's tools,
# e.g. mrcal-show-projection-uncertainty camera.cameramodel).
#
#   calib run --images photos/ --config configs/mrcal-splined-9x6.yaml --out out/

board:
  pattern: [9, 6]
  square_size: 30 mm

detector:
  method: subpixel-edge    # its per-corner uncertainty becomes mrcal's observation weight

calibration:
  backend: mrcal
  # order 3 B-spline on a 16 x 12 knot grid covering a 100 degree horizontal field of view;
  # fewer knots (e.g. Nx=10_Ny=8) need fewer views.  LENSMODEL_OPENCV8 is the parametric choice.
  model: LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=100
  min_views: 10
  focal_estimate: null     # px; null = from OpenCV's initCameraMatrix2D
  board_warp: true         # also solve for the board's deviation from flat
  regularization: true     # mrcal's light regularisation (keeps the spline smooth where no data)
  outliers:
    enabled: true          # mrcal rejects outlier corners itself; calib rejects outlier views
    view_threshold: 3.0

output:
  formats: auto            # cameramodel, corners-vnl, json, report
