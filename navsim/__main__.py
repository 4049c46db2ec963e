"""``python -m navsim``: the same as the ``navsim`` command."""

import sys

from navsim.cli.main import main

sys.exit(main())
