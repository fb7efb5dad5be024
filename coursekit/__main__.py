"""``python -m coursekit``: the ``coursekit`` command line."""

import sys

from coursekit.cli import main

sys.exit(main())
