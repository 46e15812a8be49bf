"""The one way parameter sets (dataclasses) are read from and written to plain dicts.

Protocol and session files carry parameter sets as YAML mappings. Each dataclass declares the
ranges of its fields in ``BOUNDS`` (name -> ``(lo, hi)`` inclusive, or :data:`POSITIVE`); their
types come from the defaults (:func:`rigval.io.schema.dataclass_fields`). An unknown key, a value
of the wrong type or out of range is an error that names it; lists become tuples where the
dataclass holds tuples.
"""

from __future__ import annotations

from dataclasses import asdict, fields

POSITIVE = {"lo": 0, "lo_open": True}     # a BOUNDS entry: a number > 0


class ConfigMixin:
    """``from_dict`` / ``to_dict`` for parameter dataclasses."""

    BOUNDS: dict = {}

    @classmethod
    def schema(cls) -> dict:
        """Its keys as :class:`rigval.io.schema.Field` s."""
        from .io.schema import dataclass_fields
        return dataclass_fields(cls)

    @classmethod
    def from_dict(cls, d: dict, path="parameters", where: str = ""):
        """An instance from the mapping ``d``, checked against :meth:`schema` (an
        :class:`~rigval.io.errors.InputError` naming ``path`` and ``where<key>`` otherwise)."""
        from .io.schema import check_mapping
        given = set(d or {})
        values = check_mapping(path, d, cls.schema(), where)
        return cls(**{k: tuple(v) if isinstance(v, list) and isinstance(getattr(cls, k, None), tuple) else v
                      for k, v in values.items() if k in given})

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


__all__ = ["POSITIVE", "ConfigMixin", "fields"]
