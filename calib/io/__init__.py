"""Stage 5 of the pipeline: reading images and writing every output file.

All writers are atomic (temporary file + ``os.replace``, see
:mod:`calib.io.atomic`).
"""

from calib.io.atomic import atomic_open, atomic_path
from calib.io.cameramodel import read_cameramodel, to_cameramodel, write_cameramodel
from calib.io.corners_vnl import read_corners_vnl, write_corners_vnl
from calib.io.images import IMAGE_SUFFIXES, list_images, read_image
from calib.io.opencv_yaml import read_opencv_yaml, write_opencv_yaml
from calib.io.ros_yaml import read_ros_yaml, write_ros_yaml
from calib.io.run_json import read_run_json, to_jsonable, write_run_json

__all__ = [
    "IMAGE_SUFFIXES",
    "atomic_open",
    "atomic_path",
    "list_images",
    "read_cameramodel",
    "read_corners_vnl",
    "read_image",
    "read_opencv_yaml",
    "read_ros_yaml",
    "read_run_json",
    "to_cameramodel",
    "to_jsonable",
    "write_cameramodel",
    "write_corners_vnl",
    "write_opencv_yaml",
    "write_ros_yaml",
    "write_run_json",
]
