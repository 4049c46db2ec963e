"""The study machinery around the episode.

Scenario files, the sweep and its workers, the results store, aggregate tables, paired
comparisons, adaptive seeds and work-size checks.
"""
