"""``rigval protocols``: list the protocol files that can be run."""

from __future__ import annotations

from .common import EXIT_OK


def add_parser(sub) -> None:
    pl = sub.add_parser("protocols", help="list the protocol files that can be run",
                        description="List the protocols found (the working copy's protocols/ folder first, then "
                                    "the copy installed with the package).",
                        epilog="Example: rigval protocols")
    pl.set_defaults(func=run)


def run(args) -> int:
    """List the protocol files that can be run (``rigval protocols``)."""
    from ..resources import shipped_protocol_files
    listed = shipped_protocol_files()            # without importing a protocol, when no plug-in is installed
    if listed is None:
        from ..protocols import available, find_protocol_file, load_spec
        listed = [(name, (spec := load_spec(name)).version, spec.title, find_protocol_file(name))
                  for name in available()]
    for name, version, title, path in listed:
        print(f"{name:22s} {version:6s} {title}   [{path}]")
    return EXIT_OK
