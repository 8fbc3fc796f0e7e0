"""``python -m mlspipe`` is the ``mlspipe`` command."""

import sys

from .cli import main

sys.exit(main())
