"""robodress-camera-extrinsics: see robodress.tools.camera_extrinsics."""

from robodress.tools.camera_extrinsics import main

raise SystemExit(main())
