"""navsim: what a detector's open-set mistakes do to a drone's missions."""

__version__ = "0.1.0"
