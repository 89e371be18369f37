"""The YAML experiment files (``python -m mi_lib.train --config mi_lib/configs/NAME.yaml``), read by :mod:`mi_lib.config.loading`."""
