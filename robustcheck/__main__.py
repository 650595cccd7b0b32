"""``python -m robustcheck``: the ``robustcheck`` command."""

import sys

from robustcheck.cli import main

sys.exit(main())
