"""The suite's vocabularies as types.

Each vocabulary (outcomes, statuses, losses, bases, recommendations) is a :class:`Vocabulary`: a string-valued
enum whose members *are* their text, wherever they go: written into result files, JSON and the history they are
the same characters as before, they compare and hash equal to that text, so files written by earlier versions
read back as members, and a pandas column of them is compared with a member as with a string. Spot flags are an
:class:`enum.IntFlag` in :mod:`rigval.estimator.image.spots`.
"""

from __future__ import annotations

from enum import Enum


class Vocabulary(str, Enum):
    """A string-valued enum whose members print, format, show (``repr``, so messages listing them read as before)
    and hash as their value."""

    __repr__ = str.__repr__
    __str__ = str.__str__
    __format__ = str.__format__
    __hash__ = str.__hash__

    @classmethod
    def parse(cls, text: str) -> "Vocabulary":
        """The member whose text is ``text``; ValueError listing the members otherwise."""
        try:
            return cls(text)
        except ValueError:
            raise ValueError(f"{text!r} is not a {cls.__name__}; expected one of "
                             f"{', '.join(repr(m.value) for m in cls)}") from None


def _represent(dumper, member):
    return dumper.represent_str(str(member))


try:                                   # a member written into YAML (a session's or a rig's file) is its text
    import yaml
    yaml.SafeDumper.add_multi_representer(Vocabulary, _represent)
except ImportError:                    # pragma: no cover - PyYAML is a dependency
    pass
