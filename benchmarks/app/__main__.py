"""``python -m benchmarks.app``: the same entry point as the ``gmapd`` console script."""
import sys

from benchmarks.app.cli import main

sys.exit(main())
