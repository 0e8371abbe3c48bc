"""Synthetic checkerboard images with exact ground truth (being split into modules)."""

from calib.synth.renderer import *  # noqa: F401,F403
from calib.synth.renderer import __all__, _Renderer, _SCENARIOS, _Scene, _View  # noqa: F401
