"""The layout of a colour picture, as the renderer (:mod:`jenga_core.sim.render`), a robot's
camera and every segmenter take it: (height, width, 3) uint8 RGB. No MuJoCo here, so that the
robot interface and perception can name it without importing the simulator."""

RGB_NDIM = 3
"""Axes of a picture (height, width, channels): a count."""
RGB_CHANNELS = 3
"""Colour channels of a picture (red, green, blue): a count."""
