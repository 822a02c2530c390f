<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hvsa</name>
  <!-- Keep equal to VERSION in setup.py; test/test_packaging.py checks it. -->
  <version>0.1.0</version>
  <description>
    Control of compliant (variable-stiffness, tendon-driven) robot arms on ROS 2: control laws
    and controller node (hvsa_control), simulator node (hvsa_sim), scenarios and analysis tools.
  </description>
  <maintainer email="hvsa-maintainers@example.com">hvsa maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>example-robot-data</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags has no rosdep key; it comes from pip (see setup.py install_requires). -->
  <!-- launch/*.py need these on a full ROS install; PyPI has no wheels of them. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
