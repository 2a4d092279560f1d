from probelit.apps.cli import main

raise SystemExit(main())
