"""``python -m mlspipe`` is the ``mlspipe`` command."""

import sys

from .cli import main

if __name__ == "__main__":  # not when a child process (multiprocessing's spawn) imports this module
    sys.exit(main())
