"""``python -m quadid.cli`` runs the ``quadid`` command."""

import sys

from . import main

sys.exit(main())
