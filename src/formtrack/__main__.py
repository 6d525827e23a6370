"""``python -m formtrack`` runs the command-line interface."""

import sys

from formtrack.cli import main

sys.exit(main())
