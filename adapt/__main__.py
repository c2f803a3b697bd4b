from adapt.cli import main

raise SystemExit(main())
