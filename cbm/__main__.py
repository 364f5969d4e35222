"""``python -m cbm``: the same entry point as the ``cbm`` command."""

import sys

from cbm.cli import main

sys.exit(main())
