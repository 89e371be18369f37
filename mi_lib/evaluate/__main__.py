"""``python -m mi_lib.evaluate``: see :func:`mi_lib.evaluate.protocols.main`."""
import sys

from mi_lib.evaluate.protocols import main

sys.exit(main())
