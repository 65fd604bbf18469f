"""``python -m vcs_cli``: the ``vcs`` command."""

import sys

from vcs_cli import main

sys.exit(main())
