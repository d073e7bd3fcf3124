"""``python -m service migrate|serve``: the same as the ``gpdmp-service`` command."""

from service.cli import main

raise SystemExit(main())
