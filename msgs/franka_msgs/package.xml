<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>franka_msgs</name>
  <version>0.1.0</version>
  <description>
    Stand-in for franka_ros2's franka_msgs, gripper part only (GraspEpsilon and the Grasp, Move
    and Homing actions), with the same names and fields, for machines where the real package is
    absent (it is not among the ROS 2 wheels on PyPI). Where franka_ros2 is installed, its
    franka_msgs replaces this package unchanged.
  </description>
  <maintainer email="maintainers@users.noreply.reskill.example">reskill maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>action_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
