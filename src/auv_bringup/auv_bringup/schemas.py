"""Node name → its parameter schema: the table the launch checks and the docs come from."""

from __future__ import annotations

from auv_cage_target.motions import PARAMETERS as CAGE_PARAMETERS
from auv_controllers.parameters import PARAMETERS as AUTOPILOT_PARAMETERS
from auv_dynamics.parameter_schema import ParameterSpec
from auv_dynamics.plant_parameters import PARAMETERS as PLANT_PARAMETERS
from auv_ros.contract import AUTOPILOT_NODE, CAGE_NODE, PLANT_NODE

SCHEMAS: dict[str, tuple[ParameterSpec, ...]] = {
    PLANT_NODE: PLANT_PARAMETERS,
    AUTOPILOT_NODE: AUTOPILOT_PARAMETERS,
    CAGE_NODE: CAGE_PARAMETERS,
}
"""Node name → its parameter schema."""

ROS_DECLARED = ("use_sim_time",)
"""Parameters rclpy declares on every node (not in the schemas)."""
