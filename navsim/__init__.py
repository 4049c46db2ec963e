"""navsim: what a detector's open-set mistakes do to a drone's missions."""

__version__ = "0.1.0"

ENV_ID = "navsim/Navigate-v0"
"""The Gymnasium environment (``navsim.gym.NavigateEnv``) registered when navsim is imported."""


def _register_environment() -> None:
    """Register ``ENV_ID`` with Gymnasium by name only.

    Nothing else of navsim loads here: a render must choose MuJoCo's GL backend before mujoco
    is imported.
    """
    try:
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium is a dependency
        return
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="navsim.gym:NavigateEnv")


_register_environment()
