"""``python -m zoe_env``: the ``zoe`` command line."""

import sys

from zoe_env.cli import main

sys.exit(main())
