"""The nominal pipeline of Sec. 4.3: RRT* → minimum snap → SE(3) (or LQR) controller."""

from tcbf_drake.nominal.lqr import LqrController
from tcbf_drake.nominal.minsnap import MinimumSnapConfig, minimum_snap
from tcbf_drake.nominal.planner import PlannerConfig, PlanningError, plan_rrt_star
from tcbf_drake.nominal.reference import check_controller_contract, hover_reference
from tcbf_drake.nominal.se3 import SE3Controller, SE3Gains
from tcbf_drake.nominal.source import MinimumSnapSource

__all__ = [
    "LqrController",
    "MinimumSnapConfig",
    "MinimumSnapSource",
    "PlannerConfig",
    "PlanningError",
    "SE3Controller",
    "SE3Gains",
    "check_controller_contract",
    "hover_reference",
    "minimum_snap",
    "plan_rrt_star",
]
