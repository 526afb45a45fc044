"""``python -m plumecosim``: the same command line as ``plumecosim``."""

import sys

from plumecosim.cli import main

sys.exit(main())
