"""MonoIndoor Lab: self-supervised monocular depth estimation for indoor scenes (Ji et al., ICCV 2021).

Layers, bottom to top (a module imports only from layers below it; docs/architecture.md):
geometry -> losses -> networks -> model -> train / evaluate -> experiments -> lessons.
Beside the stack: config (typed dataclasses with the paper's defaults), data (the synthetic world, the real
datasets, the sample layout), checkpoint, cli. Import each name from the module that defines it, e.g.
``from mi_lib.train.loop import train``, ``from mi_lib.geometry import warp``.
"""
__version__ = "0.1.0"
