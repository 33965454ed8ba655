"""uam_drake: uncalibrated image-based visual servoing of an unmanned aerial
manipulator, as a Drake systems-framework diagram.

Math lives in plain numpy functions (``uam_drake.vision``,
``uam_drake.control``); the LeafSystems only move data.
"""

__version__ = "0.1.0"
