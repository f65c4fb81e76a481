"""robodress-setup-servo: see robodress.tools.setup_servo."""

from robodress.tools.setup_servo import main

raise SystemExit(main())
