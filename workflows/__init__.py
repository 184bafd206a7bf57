"""User entry points: the ``basin-atlas`` CLI (:mod:`workflows.cli`) and one module per workflow.

The CLI module is imported on first use, so importing a workflow module loads no click group.
"""

from ..kernels.lazy import attach

_LAZY = {"cli": ("cli", None)}

__all__ = ["cli"]
__getattr__, __dir__ = attach(__name__, _LAZY)
