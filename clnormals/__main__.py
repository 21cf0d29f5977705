"""``python -m clnormals`` = the ``clnormals`` command."""

import sys

from .cli import main

sys.exit(main())
