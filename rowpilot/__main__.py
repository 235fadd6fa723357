"""`python -m rowpilot` is the `rowpilot` command (for environments without its script on PATH)."""
import sys

from rowpilot.cli import main

sys.exit(main())
