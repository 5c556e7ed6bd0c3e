<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kaplan_fcr_ros</name>
  <version>0.1.0</version>
  <description>Nordic FCR prequalification test bench: FCR governor, frequency injector,
    Kaplan plant and requirement evaluator as ROS 2 nodes, every run recorded to MCAP.</description>
  <maintainer email="kaplan-fcr-ros@example.invalid">kaplan_fcr_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every runtime dependency (setup.cfg install_requires; requirements.txt pins the tested
       versions). Keys ending in -pip install from PyPI through rosdep. rosdep has no key for
       zstandard, the mcap library or foxglove-sdk: rosdep/kaplan_fcr_ros.yaml defines them
       (docs/install.md says how to add it to rosdep's sources). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rmw_fastrtps_cpp</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-fpdf2-pip</exec_depend>
  <exec_depend>python3-markupsafe</exec_depend>
  <exec_depend>python3-zstandard-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <exec_depend>python3-pymodbus-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>mcap-ros2-support</test_depend>
  <test_depend>python3-websockets</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
