"""``python -m walkerd``: the ``walkerd`` command."""

import sys

from walkerd.cli.walkerd import main

sys.exit(main())
