"""The ``navsim`` command line: parsing and printing around the library, nothing else.

``main.py`` is the entry point (``navsim`` and ``python -m navsim``); each other module adds its
subcommands. Nothing outside this package imports it.
"""
