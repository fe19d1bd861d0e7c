"""``python -m avhead`` is the ``avhead`` command."""

from avhead.cli import main

raise SystemExit(main())
