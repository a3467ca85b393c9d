"""``python -m benchmarks``: the speed benchmark runner."""

import sys

from benchmarks.runner import main

sys.exit(main())
