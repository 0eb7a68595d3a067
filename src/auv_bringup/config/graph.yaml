# The node graph started by `auv launch`: one process per node, in this order.
# params: parameter files in config/ (ROS `node_name: ros__parameters:` form).
nodes:
  - name: auv_plant
    package: auv_dynamics
    executable: plant
    params: [plant.yaml]
  - name: depth_autopilot
    package: auv_controllers
    executable: depth_autopilot
    params: [depth_autopilot.yaml]
  - name: cage_target
    package: auv_cage_target
    executable: cage
    params: [cage.yaml]
