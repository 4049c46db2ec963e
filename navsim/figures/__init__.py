"""Pictures of sweeps and episodes.

Sweep figures from the summary table, episode pictures from traces, MuJoCo renders and the
self-contained HTML report. Figures read tables and traces; the simulation never imports them.
"""
