"""``python -m nav_gym.cli evaluate|bench``: this package's commands alone."""

import sys

from nav_gym.cli.dispatch import main

sys.exit(main())
