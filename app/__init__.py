"""telesdm: teleoperation of a PA10-6C arm with intention detection by sparse distributed memories.

The package is split by component, each a sub-package mapped from a top-level folder:

- :mod:`telesdm.kinematics` -- robot models, FK, gradient-descent IK, stylus mapping (plain library).
- :mod:`telesdm.server` -- the robot side: pybullet simulation, wire protocol, Zenoh bus.
- :mod:`telesdm.client` -- the operator side: input devices, teleop loop, viewer, recording.
- :mod:`telesdm.memory` -- sparse distributed memories, the multi-SDM classifier, intention service.

The root package holds only what every component shares: the version, the exception root
(:mod:`telesdm.errors`), typed configuration helpers (:mod:`telesdm.config`) and the CLI.
"""

from telesdm.errors import TelesdmError

__version__ = "0.1.0"

__all__ = ["TelesdmError", "__version__"]
