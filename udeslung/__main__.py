"""`python -m udeslung ...`: the `udeslung` command line."""

import sys

from .cli import main

sys.exit(main())
