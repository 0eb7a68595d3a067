# The node graph started by `auv launch`: one process per node, in this order.
# params: parameter files in config/ (ROS `node_name: ros__parameters:` form).
# host: the computer it runs on when the graph is split (`auv launch --only vehicle`;
# docs/deployment.md).
nodes:
  - name: auv_plant
    package: auv_dynamics
    executable: plant
    params: [plant.yaml]
    host: vehicle
  - name: depth_autopilot
    package: auv_controllers
    executable: depth_autopilot
    params: [depth_autopilot.yaml]
    host: vehicle
  - name: cage_target
    package: auv_cage_target
    executable: cage
    params: [cage.yaml]
    host: ship
