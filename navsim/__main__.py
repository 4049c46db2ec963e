"""``python -m navsim``: the same as the ``navsim`` command."""

import sys

from navsim.cli import main

sys.exit(main())
