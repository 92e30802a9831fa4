"""``python -m distill`` is the ``distill`` command."""

import sys

from distill.cli.main import main

sys.exit(main())
