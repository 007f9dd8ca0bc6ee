<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dct_sim</name>
  <version>0.1.0</version>
  <description>Co-simulation of synchroniser engagement in a dual clutch transmission powertrain: ROS 2 nodes (engine, actuator, plant, TCU, lockstep clock, recorder, replay), a monolithic reference master, and analysis.</description>

  <maintainer email="dev@dct-sim.example.org">dct_sim developers</maintainer>

  <license>Apache-2.0</license>

  <depend>dct_interfaces</depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- mcap, mcap-ros2-support and rosbags have no rosdep keys: pip install them (versions in requirements.txt). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
