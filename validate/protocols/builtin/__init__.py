"""The built-in protocols, one module each: every module here that defines ``PROTOCOL`` is registered
(:func:`rigval.protocols.registry`); a new protocol is its module here and its file in ``protocols/``."""
