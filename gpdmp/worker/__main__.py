"""``python -m gpdmp.worker ...``: the same command line as ``gpdmp-worker``."""

from gpdmp.worker.cli import main

raise SystemExit(main())
