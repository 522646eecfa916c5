"""``python -m walkerd``: the ``walkerd`` command."""

import sys

from walkerd.commands import main

sys.exit(main())
