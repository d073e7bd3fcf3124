"""``python -m gpdmp.service migrate|serve``: the same as the ``gpdmp-service`` command."""

from gpdmp.service.cli import main

raise SystemExit(main())
