"""vhand-live: a live, constrained human hand digital twin.

The package is laid out by the architecture:

- :mod:`vhand_live.model`       DOFs, poses, the skeleton and forward kinematics.
- :mod:`vhand_live.constraints` static limits, DIP/PIP and inter-finger coupling, keypoint fitting.
- :mod:`vhand_live.devices`     data-glove drivers, calibration and simulated gloves.
- :mod:`vhand_live.render`      the skinned hand mesh and the nine-camera renderer.
- :mod:`vhand_live.recorder`    ground-truth recordings (images, configurations, matrices).
- :mod:`vhand_live.db`          the gesture and animation database with the built-in ASL set.
- :mod:`vhand_live.daemon`      ``vhand serve``: the live pipeline and its ZeroMQ endpoints.
"""

from vhand_live.errors import VHandError

__version__ = "0.1.0"
__all__ = ["VHandError", "__version__"]
