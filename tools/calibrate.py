"""robodress-calibrate: see robodress.tools.calibrate."""

from robodress.tools.calibrate import main

raise SystemExit(main())
