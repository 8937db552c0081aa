"""``python -m bcz_lib.commands ...``: the ``bcz`` command line without its console script (chapter 0)."""

import sys

from bcz_lib.commands import main

sys.exit(main())
