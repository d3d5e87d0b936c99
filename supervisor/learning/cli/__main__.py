"""`python -m supervisor.learning.cli ...`: the research commands without the daemon's CLI."""

from supervisor.learning.cli import main

raise SystemExit(main())
