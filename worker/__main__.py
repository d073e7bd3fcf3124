"""``python -m worker ...``: the same command line as ``gpdmp-worker``."""

from worker.cli import main

raise SystemExit(main())
