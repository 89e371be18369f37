"""``python -m mi_lib.train``: see :func:`mi_lib.train.loop.main`."""
import sys

from mi_lib.train.loop import main

sys.exit(main())
