from twistopt.cli import main

raise SystemExit(main())
