from omnisynth.cli import entry

raise SystemExit(entry())
