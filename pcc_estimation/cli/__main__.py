"""``python -m pcc_estimation.cli``: the ``pcc`` command."""

import sys

from .main import main

sys.exit(main())
