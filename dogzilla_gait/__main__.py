"""``python -m dogzilla_gait``: the same as the ``dogzilla-gait`` console script."""

from __future__ import annotations

from dogzilla_gait.cli import main

raise SystemExit(main())
