"""``python -m softocc``: the ``softocc`` command."""

import sys

from .cli import main

sys.exit(main())
