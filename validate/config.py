"""The one way parameter sets (dataclasses) are read from and written to plain dicts.

Protocol and session files carry parameter sets as YAML mappings; an unknown key is
an error that names it, and lists become tuples where the dataclass holds tuples.
"""

from __future__ import annotations

from dataclasses import asdict, fields


class ConfigMixin:
    """``from_dict`` / ``to_dict`` for parameter dataclasses."""

    @classmethod
    def from_dict(cls, d: dict):
        known = {f.name: f for f in fields(cls)}
        unknown = set(d) - set(known)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} parameter(s) {sorted(unknown)}; known: {sorted(known)}")
        return cls(**{k: tuple(v) if isinstance(v, list) and isinstance(getattr(cls, k, None), tuple) else v
                      for k, v in d.items()})

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}
