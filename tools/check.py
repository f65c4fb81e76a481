"""robodress-check: see robodress.tools.check."""

from robodress.tools.check import main

raise SystemExit(main())
