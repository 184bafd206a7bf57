"""User entry points: the ``basin-atlas`` CLI (:mod:`workflows.cli`) and one module per workflow."""

__all__ = ["cli"]
