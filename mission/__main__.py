"""`python -m mission`: the same as the `mission` command."""

import sys

from mission.cli import main

sys.exit(main())
