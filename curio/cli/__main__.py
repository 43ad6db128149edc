"""`python -m curio.cli`: the `curio` command, for a checkout without the entry point."""

import sys

from curio.cli import main

sys.exit(main())
