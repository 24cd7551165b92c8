<?xml version="1.0"?>
<!-- Franka Emika Panda for reskill: kinematics and limits from the published parameters
     (modified DH: a = 0 0 0 0.0825 -0.0825 0 0.088, d = 0.333 0 0.316 0 0.384 0 0, flange 0.107,
     TCP 0.1034 beyond the flange), primitive collision shapes (URDF's own: capsules as a cylinder capped by two
     spheres, which the simulator merges back into one capsule), approximate inertias. -->
<robot name="panda">
  <link name="panda_link0">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="3.06"/><inertia ixx="0.01224" ixy="0" ixz="0" iyy="0.01224" iyz="0" izz="0.01224"/></inertial>
    <collision><origin xyz="0 0 0.06" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.12"/></geometry></collision>
  </link>
  <link name="panda_link1">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="4.97"/><inertia ixx="0.01988" ixy="0" ixz="0" iyy="0.01988" iyz="0" izz="0.01988"/></inertial>
    <!-- a capsule: a cylinder capped by two spheres of its radius -->
    <collision><origin xyz="0 0 -0.12" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.13"/></geometry></collision>
    <collision><origin xyz="0 0 -0.055" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
    <collision><origin xyz="0 0 -0.185" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <link name="panda_link2">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.65"/><inertia ixx="0.00260" ixy="0" ixz="0" iyy="0.00260" iyz="0" izz="0.00260"/></inertial>
    <!-- a capsule: a cylinder capped by two spheres of its radius -->
    <collision><origin xyz="0 -0.08 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.06" length="0.12"/></geometry></collision>
    <collision><origin xyz="0 -0.14 0" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
    <collision><origin xyz="0 -0.02 0" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <link name="panda_link3">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="3.23"/><inertia ixx="0.01292" ixy="0" ixz="0" iyy="0.01292" iyz="0" izz="0.01292"/></inertial>
    <!-- a capsule: a cylinder capped by two spheres of its radius -->
    <collision><origin xyz="0.04 0 -0.06" rpy="0 0.6 0"/><geometry><cylinder radius="0.055" length="0.08"/></geometry></collision>
    <collision><origin xyz="0.062586 0 -0.026987" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry></collision>
    <collision><origin xyz="0.017414 0 -0.093013" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry></collision>
  </link>
  <link name="panda_link4">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="3.59"/><inertia ixx="0.01436" ixy="0" ixz="0" iyy="0.01436" iyz="0" izz="0.01436"/></inertial>
    <!-- a capsule: a cylinder capped by two spheres of its radius -->
    <collision><origin xyz="-0.04 0.08 0" rpy="1.5708 0 0.4"/><geometry><cylinder radius="0.055" length="0.1"/></geometry></collision>
    <collision><origin xyz="-0.020529 0.033947 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry></collision>
    <collision><origin xyz="-0.059471 0.126053 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry></collision>
  </link>
  <link name="panda_link5">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1.23"/><inertia ixx="0.00492" ixy="0" ixz="0" iyy="0.00492" iyz="0" izz="0.00492"/></inertial>
    <!-- a capsule: a cylinder capped by two spheres of its radius -->
    <collision><origin xyz="0 0.03 -0.15" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.16"/></geometry></collision>
    <collision><origin xyz="0 0.03 -0.07" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
    <collision><origin xyz="0 0.03 -0.23" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <link name="panda_link6">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1.67"/><inertia ixx="0.00668" ixy="0" ixz="0" iyy="0.00668" iyz="0" izz="0.00668"/></inertial>
    <!-- a capsule: a cylinder capped by two spheres of its radius -->
    <collision><origin xyz="0.044 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.05" length="0.06"/></geometry></collision>
    <collision><origin xyz="0.074 0 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
    <collision><origin xyz="0.014 0 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <link name="panda_link7">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.74"/><inertia ixx="0.00296" ixy="0" ixz="0" iyy="0.00296" iyz="0" izz="0.00296"/></inertial>
    <!-- a capsule: a cylinder capped by two spheres of its radius -->
    <collision><origin xyz="0 0 0.04" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.04"/></geometry></collision>
    <collision><origin xyz="0 0 0.06" rpy="0 0 0"/><geometry><sphere radius="0.045"/></geometry></collision>
    <collision><origin xyz="0 0 0.02" rpy="0 0 0"/><geometry><sphere radius="0.045"/></geometry></collision>
  </link>
  <link name="panda_hand">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.73"/><inertia ixx="0.00292" ixy="0" ixz="0" iyy="0.00292" iyz="0" izz="0.00292"/></inertial>
    <collision><origin xyz="0 0 0.03" rpy="0 0 0"/><geometry><box size="0.05 0.2 0.06"/></geometry></collision>
  </link>
  <link name="panda_leftfinger">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="0.00020" ixy="0" ixz="0" iyy="0.00020" iyz="0" izz="0.00020"/></inertial>
    <collision><origin xyz="0 0.0075 0.027" rpy="0 0 0"/><geometry><box size="0.02 0.015 0.054"/></geometry></collision>
  </link>
  <link name="panda_rightfinger">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="0.00020" ixy="0" ixz="0" iyy="0.00020" iyz="0" izz="0.00020"/></inertial>
    <collision><origin xyz="0 -0.0075 0.027" rpy="0 0 0"/><geometry><box size="0.02 0.015 0.054"/></geometry></collision>
  </link>
  <joint name="panda_joint1" type="revolute"><parent link="panda_link0"/><child link="panda_link1"/><origin xyz="0 0 0.333" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/></joint>
  <joint name="panda_joint2" type="revolute"><parent link="panda_link1"/><child link="panda_link2"/><origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/><limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/></joint>
  <joint name="panda_joint3" type="revolute"><parent link="panda_link2"/><child link="panda_link3"/><origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/></joint>
  <joint name="panda_joint4" type="revolute"><parent link="panda_link3"/><child link="panda_link4"/><origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/><limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/></joint>
  <joint name="panda_joint5" type="revolute"><parent link="panda_link4"/><child link="panda_link5"/><origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/></joint>
  <joint name="panda_joint6" type="revolute"><parent link="panda_link5"/><child link="panda_link6"/><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/><limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/></joint>
  <joint name="panda_joint7" type="revolute"><parent link="panda_link6"/><child link="panda_link7"/><origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/></joint>
  <link name="panda_link8"/>
  <joint name="panda_joint8" type="fixed"><parent link="panda_link7"/><child link="panda_link8"/><origin xyz="0 0 0.107" rpy="0 0 0"/></joint>
  <joint name="panda_hand_joint" type="fixed"><parent link="panda_link8"/><child link="panda_hand"/><origin xyz="0 0 0" rpy="0 0 -0.7853981633974483"/></joint>
  <joint name="panda_finger_joint1" type="prismatic"><parent link="panda_hand"/><child link="panda_leftfinger"/><origin xyz="0 0 0.0584" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.0" upper="0.04" effort="100" velocity="0.2"/></joint>
  <joint name="panda_finger_joint2" type="prismatic"><parent link="panda_hand"/><child link="panda_rightfinger"/><origin xyz="0 0 0.0584" rpy="0 0 0"/><axis xyz="0 -1 0"/><limit lower="0.0" upper="0.04" effort="100" velocity="0.2"/></joint>
  <link name="panda_hand_tcp"/>
  <joint name="panda_hand_tcp_joint" type="fixed"><parent link="panda_hand"/><child link="panda_hand_tcp"/><origin xyz="0 0 0.1034" rpy="0 0 0"/></joint>
</robot>
