<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>auv_sim</name>
  <version>0.1.0</version>
  <description>Closed-loop simulation and Monte-Carlo studies of the depth autopilot (core, no ROS).</description>
  <maintainer email="controls@example.com">AUV controls team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>auv_dynamics</exec_depend>
  <exec_depend>auv_controllers</exec_depend>
  <exec_depend>auv_cage_target</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-threadpoolctl</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
