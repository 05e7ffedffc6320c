"""The application layer: the ``gmapd`` command line and the demo.

It is the only code that imports everything (the rest of ``benchmarks``, ``sim`` and
``tracker``); nothing imports it back. The layer contract is in ``pyproject.toml``
(``[tool.importlinter]``) and ``docs/architecture.md``.
"""
