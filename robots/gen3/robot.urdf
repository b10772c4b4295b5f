<?xml version="1.0"?>
<!-- Kinova Gen3 (7 DoF) with a Robotiq 2F-85. Written by robots/generate.py from ../shared/reference/robot-kinematics.md;
     collision polytopes bounding the vendor meshes (shapes.json: robosuite 1.5.2 (MuJoCo 3.3.7) collision meshes of Kinova3 + Robotiq85Gripper; robots/derive_shapes.py). -->
<robot name="gen3">
  <link name="base_link">
    <collision><geometry><mesh filename="collision/base_link.obj"/></geometry></collision>
  </link>
  <link name="shoulder_link">
    <collision><geometry><mesh filename="collision/shoulder_link.obj"/></geometry></collision>
  </link>
  <link name="half_arm_1_link">
    <collision><geometry><mesh filename="collision/half_arm_1_link.obj"/></geometry></collision>
  </link>
  <link name="half_arm_2_link">
    <collision><geometry><mesh filename="collision/half_arm_2_link.obj"/></geometry></collision>
  </link>
  <link name="forearm_link">
    <collision><geometry><mesh filename="collision/forearm_link.obj"/></geometry></collision>
  </link>
  <link name="spherical_wrist_1_link">
    <collision><geometry><mesh filename="collision/spherical_wrist_1_link.obj"/></geometry></collision>
  </link>
  <link name="spherical_wrist_2_link">
    <collision><geometry><mesh filename="collision/spherical_wrist_2_link.obj"/></geometry></collision>
  </link>
  <link name="bracelet_link">
    <collision><geometry><mesh filename="collision/bracelet_link.obj"/></geometry></collision>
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
  <link name="gripper">
    <collision><geometry><mesh filename="collision/gripper.obj"/></geometry></collision>
  </link>
  <joint name="gripper_joint" type="fixed"><parent link="flange"/><child link="gripper"/><origin xyz="0 0 0"/></joint>
  <link name="left_finger">
    <collision><geometry><mesh filename="collision/left_finger.obj"/></geometry></collision>
  </link>
  <joint name="left_finger_joint" type="fixed"><parent link="flange"/><child link="left_finger"/><origin xyz="0 0 0"/></joint>
  <link name="right_finger">
    <collision><geometry><mesh filename="collision/right_finger.obj"/></geometry></collision>
  </link>
  <joint name="right_finger_joint" type="fixed"><parent link="flange"/><child link="right_finger"/><origin xyz="0 0 0"/></joint>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed"><parent link="flange"/><child link="tcp"/><origin xyz="0 -0 0.130324" rpy="0 0 -1.5707923267949"/></joint>
</robot>
