"""navsim: what a detector's open-set mistakes do to a drone's missions."""

import importlib.abc
import importlib.util
import sys

__version__ = "0.1.0"

ENV_ID = "navsim/Navigate-v0"
"""The Gymnasium environment (``navsim.gym.NavigateEnv``), registered with Gymnasium as soon as
both navsim and gymnasium are imported, in either order."""


def _register_environment() -> None:
    """Register ``ENV_ID`` with Gymnasium by name only (nothing else of navsim loads here)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="navsim.gym:NavigateEnv")


class _RegisterAfterGymnasium(importlib.abc.MetaPathFinder):
    """Registers the environment the moment gymnasium has been imported, then steps aside.

    Importing navsim does not import gymnasium (a command that flies no policy never pays for
    it, and a render must choose MuJoCo's GL backend before anything imports mujoco): the
    first ``import gymnasium`` after navsim's finds gymnasium as usual, runs it, then registers.
    """

    def find_spec(self, name, path, target=None):  # noqa: ANN001, ANN201 - the finder protocol
        if name != "gymnasium":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            spec.loader = _ThenRegister(spec.loader)
        return spec


class _ThenRegister(importlib.abc.Loader):
    """A loader that runs gymnasium's own, then registers ``ENV_ID``."""

    def __init__(self, loader: importlib.abc.Loader) -> None:
        self._loader = loader

    def create_module(self, spec):  # noqa: ANN001, ANN201 - the loader protocol
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:  # noqa: ANN001 - the loader protocol
        self._loader.exec_module(module)
        _register_environment()

    def __getattr__(self, name: str):  # noqa: ANN204 - resource readers and the like
        return getattr(self._loader, name)


if "gymnasium" in sys.modules:
    _register_environment()
else:
    sys.meta_path.insert(0, _RegisterAfterGymnasium())
