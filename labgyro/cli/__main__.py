"""``python -m labgyro.cli``: the ``labgyro`` command."""

import sys

from labgyro.cli import main

sys.exit(main())
