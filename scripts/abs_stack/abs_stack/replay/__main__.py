"""``python -m abs_stack.replay``: the same as the ``replay`` console script."""

import sys

from abs_stack.replay.cli import main

sys.exit(main())
