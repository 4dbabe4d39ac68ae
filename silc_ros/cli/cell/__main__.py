"""``python -m silc_ros.cli.cell``: the same as ``silc-cell``."""
import sys

from . import main

sys.exit(main())
