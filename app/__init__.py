"""telesdm: teleoperation of a PA10-6C arm with intention detection by sparse distributed memories.

This root package (folder ``app/``) holds the CLI, one module per subcommand
(:mod:`telesdm.commands`), the typed configuration (:mod:`telesdm.config`), the exception root
(:mod:`telesdm.errors`), the health check and the data-set recorder. The parts are subpackages:
:mod:`telesdm.protocol` (the contract), :mod:`telesdm.server`, :mod:`telesdm.client`,
:mod:`telesdm.intent` (the three processes), :mod:`telesdm.kinematics`, :mod:`telesdm.memory`
(plain libraries) and :mod:`telesdm.experiments`. See ``docs/architecture.md``.
"""

from telesdm.errors import TelesdmError

__version__ = "0.1.0"

__all__ = ["TelesdmError", "__version__"]
