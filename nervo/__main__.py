from nervo.cli import main

raise SystemExit(main())
