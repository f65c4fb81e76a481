"""robodress-scan: see robodress.tools.scan."""

from robodress.tools.scan import main

raise SystemExit(main())
