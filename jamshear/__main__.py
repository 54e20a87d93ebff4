"""``python -m jamshear ...``: the same as the ``jamshear`` command."""

import sys

from jamshear.cli import main

sys.exit(main())
