"""The shipped scenarios and perception-model library, installed as ``navsim.scenarios``.

This folder stays at the top of the repository (``scenarios/paper.toml``,
``scenarios/perception/*.toml``); ``pyproject.toml`` maps it to the package ``navsim.scenarios``
so that a wheel or ``pip install .`` carries the TOML files as package data, and navsim finds
them through ``importlib.resources`` wherever it is installed (editable installs included).
It holds no code.
"""
