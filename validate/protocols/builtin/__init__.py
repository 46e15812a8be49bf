"""The built-in protocols, one module each: every module here that defines ``PROTOCOL`` is registered
(:func:`rigval.protocols.registry`); a new protocol is its module here and its file in ``protocols/``.

Each module has the same functions, documented here once: ``run(spec, session=None, progress=None,
executor=None) -> ProtocolResult``, set as its class's ``run`` (:meth:`rigval.protocols.base.Protocol.run`);
its report's figures, ``figure_*(result) -> matplotlib.figure.Figure`` (:attr:`Protocol.figures`); and,
where it makes one, ``synthetic_session(spec) -> Session``, the synthetic session of the protocol file's
scenario (``spec``, a :class:`~rigval.protocols.spec.ProtocolSpec`) that ``run`` measures when it is given
none.
"""
