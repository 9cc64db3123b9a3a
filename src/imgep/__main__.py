"""``python -m imgep`` is the ``imgep`` command."""

import sys

from imgep.cli import main

sys.exit(main())
