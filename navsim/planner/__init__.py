"""Planning: voxel occupancy, the compiled A*, line-of-sight shortening."""

from navsim.planner.grid import Occupancy, VoxelGrid, belief_radii
from navsim.planner.plan import Plan, plan_path
from navsim.planner.search import PlanResult, astar
from navsim.planner.shorten import shorten_path

__all__ = [
    "Occupancy",
    "Plan",
    "PlanResult",
    "VoxelGrid",
    "astar",
    "belief_radii",
    "plan_path",
    "shorten_path",
]
