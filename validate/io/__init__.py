"""Reading and writing every file format, with the errors users see."""

from .errors import InputError, atomic_write

__all__ = ["InputError", "atomic_write"]
