from omnisynth.commands import main

raise SystemExit(main())
