"""``python -m rpbc_dist.cli``: the ``rpbc-dist`` command line."""

from rpbc_dist.cli import main

raise SystemExit(main())
