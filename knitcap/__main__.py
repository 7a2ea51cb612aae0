"""``python -m knitcap``."""

import sys

from knitcap.cli import main

sys.exit(main())
