<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kaplan_fcr_ros</name>
  <version>0.1.0</version>
  <description>Nordic FCR prequalification test bench: FCR governor, frequency injector,
    Kaplan plant and requirement evaluator as ROS 2 nodes, every run recorded to MCAP.</description>
  <maintainer email="kaplan-fcr-ros@example.invalid">kaplan_fcr_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
