<?xml version="1.0"?>
<!-- Kinova Gen3 (7 DoF) with a Robotiq 2F-85. Written by robots/generate.py from ../shared/reference/robot-kinematics.md;
     collision shapes are primitives from the vendor datasheets. -->
<robot name="gen3">
  <link name="base_link">
    <collision><origin xyz="0 0 0.078215" rpy="0 0 0"/><geometry><cylinder radius="0.055" length="0.15643"/></geometry></collision>
  </link>
  <link name="shoulder_link">
    <collision><origin xyz="0 0.0026875 -0.06419" rpy="-3.09974919939124 0 -0"/><geometry><cylinder radius="0.05" length="0.128492471"/></geometry></collision>
  </link>
  <link name="half_arm_1_link">
    <collision><origin xyz="0 -0.10519 -0.0031875" rpy="1.60108936717688 0 0"/><geometry><cylinder radius="0.05" length="0.210476566"/></geometry></collision>
  </link>
  <link name="half_arm_2_link">
    <collision><origin xyz="0 0.0031875 -0.10519" rpy="-3.11129961320781 0 -0"/><geometry><cylinder radius="0.045" length="0.210476566"/></geometry></collision>
  </link>
  <link name="forearm_link">
    <collision><origin xyz="0 -0.104215 -0.0031875" rpy="1.60137260274021 0 0"/><geometry><cylinder radius="0.045" length="0.208527469"/></geometry></collision>
  </link>
  <link name="spherical_wrist_1_link">
    <collision><origin xyz="0 8.7525e-05 -0.052965" rpy="-3.13994014872187 0 -0"/><geometry><cylinder radius="0.04" length="0.105930145"/></geometry></collision>
  </link>
  <link name="spherical_wrist_2_link">
    <collision><origin xyz="0 -0.052965 -8.7525e-05" rpy="1.57244883166282 0 0"/><geometry><cylinder radius="0.04" length="0.105930145"/></geometry></collision>
  </link>
  <link name="bracelet_link">
    <collision><origin xyz="0 0 -0.0307625" rpy="3.14159265358979 0 0"/><geometry><cylinder radius="0.04" length="0.061525"/></geometry></collision>
  </link>
  <joint name="joint_1" type="continuous"><parent link="base_link"/><child link="shoulder_link"/><origin xyz="0 0 0.15643" rpy="3.14159265358979 0 0"/><axis xyz="0 0 1"/><limit effort="39" velocity="1.3963"/></joint>
  <joint name="joint_2" type="revolute"><parent link="shoulder_link"/><child link="half_arm_1_link"/><origin xyz="0 0.005375 -0.12838" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-2.24" upper="2.24" effort="39" velocity="1.3963"/></joint>
  <joint name="joint_3" type="continuous"><parent link="half_arm_1_link"/><child link="half_arm_2_link"/><origin xyz="0 -0.21038 -0.006375" rpy="-1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit effort="39" velocity="1.3963"/></joint>
  <joint name="joint_4" type="revolute"><parent link="half_arm_2_link"/><child link="forearm_link"/><origin xyz="0 0.006375 -0.21038" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-2.57" upper="2.57" effort="39" velocity="1.3963"/></joint>
  <joint name="joint_5" type="continuous"><parent link="forearm_link"/><child link="spherical_wrist_1_link"/><origin xyz="0 -0.20843 -0.006375" rpy="-1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit effort="9" velocity="1.2218"/></joint>
  <joint name="joint_6" type="revolute"><parent link="spherical_wrist_1_link"/><child link="spherical_wrist_2_link"/><origin xyz="0 0.00017505 -0.10593" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-2.09" upper="2.09" effort="9" velocity="1.2218"/></joint>
  <joint name="joint_7" type="continuous"><parent link="spherical_wrist_2_link"/><child link="bracelet_link"/><origin xyz="0 -0.10593 -0.00017505" rpy="-1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit effort="9" velocity="1.2218"/></joint>
  <link name="flange"/>
  <joint name="flange_joint" type="fixed"><parent link="bracelet_link"/><child link="flange"/><origin xyz="0 0 -0.061525" rpy="3.14159265358979 0 0"/></joint>
  <link name="gripper"><collision><origin xyz="0 0 0.05"/><geometry><box size="0.085 0.045 0.1"/></geometry></collision></link>
  <joint name="gripper_joint" type="fixed"><parent link="flange"/><child link="gripper"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="left_finger"><collision><origin xyz="0 0 0.03"/><geometry><box size="0.012 0.022 0.06"/></geometry></collision></link>
  <joint name="left_finger_joint" type="fixed"><parent link="gripper"/><child link="left_finger"/><origin xyz="0.0485 0 0.1"/></joint>
  <link name="right_finger"><collision><origin xyz="0 0 0.03"/><geometry><box size="0.012 0.022 0.06"/></geometry></collision></link>
  <joint name="right_finger_joint" type="fixed"><parent link="gripper"/><child link="right_finger"/><origin xyz="-0.0485 0 0.1"/></joint>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed"><parent link="gripper"/><child link="tcp"/><origin xyz="0 0 0.15"/></joint>
</robot>
