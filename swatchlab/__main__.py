from swatchlab.cli import main

raise SystemExit(main())
