"""`python -m alda.cli`: the `alda` command."""

import sys

from alda.cli import main

sys.exit(main())
