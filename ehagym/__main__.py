"""``python -m ehagym``: the ``ehagym`` command line (:mod:`ehagym.cli`)."""

import sys

from ehagym.cli import main

sys.exit(main())
