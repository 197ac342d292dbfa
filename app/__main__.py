"""``python -m telesdm`` is the ``telesdm`` command."""

import sys

from telesdm.cli import main

sys.exit(main())
