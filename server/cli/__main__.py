"""``python -m server.cli``: the ``jenga`` command line."""

from server.cli import main

raise SystemExit(main())
