"""``python -m robustcheck.cli``: the ``robustcheck`` command."""

import sys

from robustcheck.cli import main

sys.exit(main())
