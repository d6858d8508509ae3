"""``python -m train``: the ``obsgym`` command (same as ``python -m train.cli``)."""

import sys

from train.cli import main

sys.exit(main())
