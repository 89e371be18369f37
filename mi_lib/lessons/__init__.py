"""Presentation code the course notebooks call: widget callbacks and figures, one module per notebook."""
