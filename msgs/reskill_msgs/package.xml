<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>reskill_msgs</name>
  <version>0.1.0</version>
  <description>
    reskill's own ROS 2 interfaces: the simulator's ground-truth world state and episode reset;
    the learning nodes' belief, symbolic state, failure mode, skill events, training progress and
    model announcements; failure classification and model loading; task execution and recovery
    training as actions.
    The Rust crate in the folder above carries the same types for the nodes.
  </description>
  <maintainer email="maintainers@users.noreply.reskill.example">reskill maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>
  <depend>action_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
